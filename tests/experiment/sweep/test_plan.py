"""A sweep's plan: scenes x draws x variants, scale 0 drawn once, names that say every factor, the experiment's
run of each task, and a noise seed of each scene's own."""

from __future__ import annotations

from rescuemap.experiment.sweep.config import FusionSpec, parse_sweep_config
from rescuemap.experiment.sweep.plan import Draw, Scene, draws, plan, scenes, variants

SWEEP = parse_sweep_config(
    '[sweep]\narenas = ["yellow", "red"]\narena_seeds = [0, 3]\npositions = ["1", "2"]\nnoise_seeds = [4, 5, 6]\n'
    'noise_scales = [0.0, 1.5]\nsensors = ["ir", "both"]\nsensor_models = ["murphy", "bounded"]\n'
    "resolutions_m = [0.05, 0.1]\n"
    '[[fusion]]\nmethod = "dumb"\n[[fusion]]\nmethod = "bayes"\nprior = [0.98, 0.5]\n'
)


def test_every_combination_once_and_the_ideal_readings_once() -> None:
    assert len(scenes(SWEEP)) == 2 * 2 * 2
    assert draws(SWEEP) == [Draw(4, 0.0), Draw(4, 1.5), Draw(5, 1.5), Draw(6, 1.5)]
    assert len(variants(SWEEP)) == 2 * 3 * 2 * 2
    tasks = plan(SWEEP)
    assert len(tasks) == 8 * 4 * 24 == len({t.name for t in tasks})
    assert tasks[0].name == "yellow-0-p1-n4-x0.0-ir-dumb-murphy-r0.05"
    assert tasks[-1].name == "red-3-p2-n6-x1.5-both-bayes-prior0.5-bounded-r0.1"


def test_a_task_is_the_experiments_run_of_its_variant() -> None:
    task = next(t for t in plan(SWEEP) if t.name == "red-3-p2-n5-x1.5-both-bayes-prior0.5-bounded-r0.1")
    key, config = task.run_key(), task.experiment(SWEEP)
    assert (key.position, key.sensor, key.method, key.bounded, key.arena_seed) == ("2", "both", "bayes", True, 3)
    assert key.fusion(config) == FusionSpec("bayes", (("prior", 0.5),)).fusion
    assert (config.arena, config.arena_seed, config.positions, config.sensors) == ("red", 3, ("2",), ("both",))
    assert (config.map.resolution_m, config.noise.error_scale) == (0.1, 1.5)
    assert task.variant.method == "bayes(prior=0.5) · bounded"


def test_each_scene_draws_its_own_noise_from_the_seed() -> None:
    a, b = Scene("yellow", 0, "1"), Scene("yellow", 0, "2")
    seeds = {s.noise_seed(d) for s in (a, b) for d in (Draw(0, 1.0), Draw(1, 1.0))}
    assert len(seeds) == 4 and all(0 <= s < 2**63 for s in seeds)
    assert a.noise_seed(Draw(0, 1.0)) == a.noise_seed(Draw(0, 2.0))  # the scale scales the same draw
