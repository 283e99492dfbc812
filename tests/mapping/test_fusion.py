import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.errors import ConfigError
from rescuemap.mapping.fusion import BAYES_LIMIT, Bayes, Dumb, LogOdds, logit, make_fusion

probs = st.lists(st.floats(0.01, 0.99), min_size=1, max_size=30)


def _run(f: object, ps: list[float]) -> float:
    fusion = make_fusion(f)  # type: ignore[arg-type]
    v = np.zeros(1)
    seen = False
    for p in ps:
        v = fusion.update(v, seen, [p])
        seen = True
    return float(fusion.to_probability(v)[0])


def test_dumb_is_the_running_mean_of_old_and_new() -> None:
    # New voxel takes the value; then the mean of old and new: 1 -> (1+0)/2 -> (0.5+1)/2.
    assert _run("dumb", [1.0]) == 1.0
    assert _run("dumb", [1.0, 0.0]) == 0.5
    assert _run("dumb", [1.0, 0.0, 1.0]) == 0.75
    # Order matters: the last reading weighs 1/2.
    assert _run("dumb", [0.0, 0.0, 1.0]) == 0.5 and _run("dumb", [1.0, 0.0, 0.0]) == 0.25


@settings(max_examples=60, deadline=None)
@given(probs)
def test_bayes_equals_formula_4(ps: list[float]) -> None:
    for prior in (0.98, 0.5):
        expected = prior
        for p in ps:
            expected = float(Bayes.update_probability(expected, p))
        assert _run(Bayes(prior=prior), ps) == pytest.approx(expected, rel=1e-9, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(probs)
def test_bayes_is_order_free(ps: list[float]) -> None:
    assert _run("bayes", ps) == pytest.approx(_run("bayes", ps[::-1]), rel=1e-9, abs=1e-12)


def test_bayes_worked_example() -> None:
    # Thesis prior 0.98, one reading of 0.3: 0.3*0.98 / (0.3*0.98 + 0.7*0.02) = 0.954545...
    assert _run("bayes", [0.3]) == pytest.approx(0.294 / (0.294 + 0.014))
    assert _run(Bayes(prior=0.5), [0.3]) == pytest.approx(0.3)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=60))
def test_probabilities_bounded_and_logodds_clamped(ps: list[float]) -> None:
    for name in ("dumb", "bayes", "logodds"):
        p = _run(name, ps)
        assert 0.0 <= p <= 1.0
    lo = LogOdds()
    p = _run(lo, ps)
    assert lo.clamp_min - 1e-9 <= p <= lo.clamp_max + 1e-9


def test_logodds_can_change_its_mind() -> None:
    # 40 hits then 40 misses: clamping lets the misses win quickly; unclamped Bayes stays occupied longer.
    ps = [0.9] * 40 + [0.1] * 12
    assert _run("logodds", ps) < 0.5
    assert _run(Bayes(prior=0.5), ps) > 0.5


def test_bayes_stays_finite() -> None:
    b = Bayes()
    v = b.update(np.zeros(3), False, [0.999999, 0.5, 1e-6])
    for _ in range(100):
        v = b.update(v, True, [1.0, 0.5, 0.0])
    assert np.all(np.isfinite(v)) and np.all(np.abs(v) <= BAYES_LIMIT)


def test_make_fusion_and_errors() -> None:
    assert isinstance(make_fusion("dumb"), Dumb)
    assert make_fusion({"name": "bayes", "prior": 0.5}) == Bayes(prior=0.5)
    assert LogOdds().params[1] == pytest.approx(float(logit(0.1192)))
    with pytest.raises(ConfigError, match="one of"):
        make_fusion("kalman")
    with pytest.raises(ConfigError, match="prior"):
        Bayes(prior=1.0)
    with pytest.raises(ConfigError, match="clamp_min"):
        LogOdds(clamp_min=0.7)
    with pytest.raises(ConfigError, match="unexpected"):
        make_fusion({"name": "bayes", "priors": 0.5})
