"""The arenas' true geometry is what MuJoCo simulates: sampled surface points lie on MuJoCo's geoms."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rescuemap.sim import MujocoBackend
from rescuemap.sim.rangefinders import ray_geomgroup
from rescuemap.sim.robot import ROBOT_GEOM_GROUP


@pytest.mark.parametrize("name", ["yellow", "orange", "red"])
def test_surface_samples_lie_on_mujoco_geoms(name: str) -> None:
    b = MujocoBackend(name, start=None)
    arena, m, d = b.arena, b.model, b.data
    mujoco.mj_forward(m, d)
    rng = np.random.default_rng(0)
    pts, nrm, owner = arena.sample_surface_with_normals(0.1, rng)
    pick = rng.choice(len(pts), 1500, replace=False)
    mask = ray_geomgroup((ROBOT_GEOM_GROUP,))
    gid = np.zeros(1, dtype=np.int32)
    delta = 1e-3
    ok, same_geom = 0, 0
    for i in pick:
        dist = mujoco.mj_ray(m, d, pts[i] + delta * nrm[i], -nrm[i], mask, 1, -1, gid)
        if abs(dist - delta) < 1e-6:
            ok += 1
            same_geom += mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(gid[0])) == arena.shapes[owner[i]].name
    assert ok / len(pick) > 0.995
    assert same_geom / ok > 0.99


def test_every_shape_is_a_geom_of_the_same_name() -> None:
    b = MujocoBackend("red", start=None)
    names = {mujoco.mj_id2name(b.model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(b.model.ngeom)}
    assert {s.name for s in b.arena.shapes} <= names
