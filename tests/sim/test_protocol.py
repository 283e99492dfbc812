"""The simulator's interface imports without MuJoCo, and so does the agent that talks to it."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import rescuemap
from rescuemap.sim import protocol

# A robot with no MuJoCo anywhere: the interface, the agent's scan loop and the scan file, in a process where
# ``import mujoco`` fails (a None entry in sys.modules makes the import raise ImportError).
_WITHOUT_MUJOCO = textwrap.dedent(
    """
    import os, sys
    sys.modules["mujoco"] = None
    env_before = dict(os.environ)

    import numpy as np
    import rescuemap.sim
    from rescuemap.sim import GroundTruthRanges, SimBackend
    from rescuemap.sim.protocol import GroundTruthBackend, PlaceTarget, SettleTimeoutError
    from rescuemap.agent.scan import Scan, ScanConfig, raster, run_scan
    from rescuemap.agent.build import build_map
    from rescuemap.agent.drive import drive_to
    from rescuemap.agent.scanfile import load_scan
    from rescuemap.geometry.frames import PtzGeometry, pose_to_transform
    from rescuemap.mapping.sensors import IR, SONAR

    class Robot:
        sonar, ir, ptz = SONAR, IR, PtzGeometry()
        def __init__(self): self.cmd, self.t = (0.0, 0.0), 0.0
        def set_ptz(self, pan, tilt): self.cmd = (pan, tilt)
        def ptz_state(self): return (*self.cmd, True)
        def settle(self, timeout_s=None): return 0.0
        def read_sonar(self): return 2.0
        def read_ir(self): return 2.5
        def pose(self): return pose_to_transform(0.0, 0.0, 0.1)
        def drive(self, left_mps, right_mps): pass
        def step(self, seconds): self.t += seconds
        def time(self): return self.t
        def place(self, where): pass

    robot = Robot()
    assert isinstance(robot, SimBackend) and not isinstance(robot, GroundTruthRanges)
    pans, tilts = raster(ScanConfig(pan_min_rad=-0.1, pan_max_rad=0.1, tilt_min_rad=0.0, tilt_max_rad=0.0,
                                    step_rad=0.1))
    scan = run_scan(robot, pans, tilts, position="1")
    assert len(scan) == 3 and not scan.has_ideal
    assert load_scan(scan.save(sys.argv[1])).position == "1"
    try:
        from rescuemap.sim import MujocoBackend
    except ImportError:
        pass
    else:
        raise AssertionError("MujocoBackend imported without MuJoCo")
    assert sys.modules["mujoco"] is None, "something imported MuJoCo"
    changed = sorted(k for k in set(env_before) | set(os.environ) if env_before.get(k) != os.environ.get(k))
    assert not changed, f"importing the simulator's interface changed the environment: {changed}"
    print("ok")
    """
)


def test_the_interface_and_the_agent_import_and_scan_without_mujoco(tmp_path: Path) -> None:
    src = str(Path(rescuemap.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("MUJOCO_GL", None)
    proc = subprocess.run(
        [sys.executable, "-c", _WITHOUT_MUJOCO, str(tmp_path / "scan.npz")],
        capture_output=True, text=True, env=env, timeout=300, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "ok"


def test_the_backend_and_the_package_name_the_one_protocol() -> None:
    import rescuemap.sim
    from rescuemap.agent import scan
    from rescuemap.sim import backend

    for name in ("SimBackend", "GroundTruthRanges", "GroundTruthBackend", "PlaceTarget", "SettleTimeoutError"):
        assert getattr(rescuemap.sim, name) is getattr(protocol, name) is getattr(backend, name)
    assert scan.GroundTruthRanges is protocol.GroundTruthRanges
    assert protocol.GroundTruthBackend in backend.MujocoBackend.__mro__
