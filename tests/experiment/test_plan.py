"""The experiment's plan: its cells, runs and scenes in a fixed order, and the box its maps cover.

The report's conclusion, worded from the numbers, is tested with the report (``tests/experiment/report``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rescuemap.arenas import get_arena
from rescuemap.experiment.config import ExperimentConfig, FusionConfig, MapConfig, NoiseConfig
from rescuemap.experiment.plan import cells, plan, scenes
from rescuemap.experiment.work import map_bounds
from rescuemap.mapping.fusion import Bayes


def test_plan_has_the_thesis_runs_then_the_variants() -> None:
    config = ExperimentConfig()
    assert config.noise.seeds == 5 and config.arena_seeds == 1
    keys = plan(config)
    main = [k for k in keys if k.main]
    # 27 thesis cells (3 positions x 3 sensors x 3 methods) with their 5 noise seeds, then the extra variants (each
    # on 9 cells, the IR-literal one only on the 6 maps that use the IR) with the first 2, seed by seed in a cell.
    from rescuemap.experiment.plan import EXTRA_VARIANTS

    extra = sum(6 if v[-1] else 9 for v in EXTRA_VARIANTS)
    assert len(main) == 27 * 5 and keys[: 27 * 5] == main
    assert config.fusion.extra_seeds == 2 and len(keys) == 27 * 5 + extra * 2
    assert {k.seed for k in keys if not k.main} == {0, 1}
    assert len({k.name for k in keys}) == len(keys)
    assert [k.name for k in keys[:6]] == [*(f"a0_p1_sonar_dumb_s{s}" for s in range(5)), "a0_p1_sonar_bayes_s0"]
    assert keys[7].cell == "a0_p1_sonar_bayes" and keys[7].scene == (0, "1") and keys[7].seed == 2
    prior = next(k for k in keys if k.variant == "bayes_prior0.5")
    assert prior.fusion(config) == Bayes(prior=0.5) and not prior.bounded and not prior.ir_literal
    assert next(k for k in keys if k.variant == "logodds_bounded").bounded
    literal = [k for k in keys if k.variant == "bayes_ir_literal"]
    assert len(literal) == 12 and {k.sensor for k in literal} == {"ir", "both"} and all(k.ir_literal for k in literal)
    assert literal[0].fusion(config) == Bayes(prior=0.98)
    assert next(k for k in keys if k.name == "a0_p2_both_bayes_s3").fusion(config) == Bayes(prior=0.98)
    assert len(plan(replace(config, fusion=FusionConfig(extra_variants=False)))) == 27 * 5
    assert cells(config) == [k for k in keys if k.seed == 0]
    every = plan(replace(config, fusion=FusionConfig(extra_seeds=5)))  # the extra variants at every seed too
    assert len(every) == (27 + extra) * 5


def test_plan_with_arena_seeds_and_one_noise_seed() -> None:
    config = replace(ExperimentConfig(arena_seed=7, arena_seeds=2), noise=NoiseConfig(seeds=1))
    keys = plan(config)
    from rescuemap.experiment.plan import EXTRA_VARIANTS

    assert len(keys) == 2 * (27 + sum(6 if v[-1] else 9 for v in EXTRA_VARIANTS))
    # The thesis's runs of both arenas first, then the variants of both.
    assert [k.arena_seed for k in keys[:54]] == [7] * 27 + [8] * 27
    assert keys[27].name == "a8_p1_sonar_dumb_s0" and keys[54].name == "a7_p1_sonar_bayes_prior0.5_s0"
    assert scenes(config) == [(7, "1"), (7, "2"), (7, "3"), (8, "1"), (8, "2"), (8, "3")]
    assert config.arena_seed_list == (7, 8)


def test_maps_cover_the_arena_and_the_margin() -> None:
    config = replace(ExperimentConfig(), map=MapConfig(margin_m=0.25))
    lo, hi = get_arena("yellow", 0).bounds()
    (x0, y0, z0), (x1, y1, z1) = map_bounds(config)
    assert np.allclose([x0, y0, z0], lo - 0.25) and np.allclose([x1, y1, z1], hi + 0.25)
