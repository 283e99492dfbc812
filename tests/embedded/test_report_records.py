"""A worst-case record (``rescuemap cpu --json``, ``make bench``'s ``cpu`` data) names the kernel's model with
every parameter, ``free_falloff`` explicit whatever its value, and reads back as it was written."""

from __future__ import annotations

import json
from typing import Any

import pytest

from rescuemap.embedded.kernel import KernelConfig
from rescuemap.embedded.report import WorstCase, worst_case
from rescuemap.errors import ConfigError
from rescuemap.mapping.models import Bounded, Murphy, SensorModel, Spread, model_from_dict

MODELS = [Murphy(), Bounded(), Spread(free_falloff=True), Spread(free_falloff=False), Spread(footprint_m=0.3)]


@pytest.fixture(scope="module")
def records() -> dict[str, tuple[WorstCase, dict[str, Any]]]:
    """The IR's worst case at 0.05 m under each model (the line: a fraction of a second), and its record as JSON
    gives it back."""
    out = {}
    for model in MODELS:
        (case,) = worst_case(0.05, (5.0,), ("ir",), model=model)
        out[repr(model)] = (case, json.loads(json.dumps(case.to_dict())))
    return out


@pytest.mark.parametrize("model", MODELS, ids=repr)
def test_a_record_names_the_model_and_reads_back(
    model: SensorModel, records: dict[str, tuple[WorstCase, dict[str, Any]]]
) -> None:
    case, record = records[repr(model)]
    assert model_from_dict(record["sensor_model"]) == KernelConfig.for_model(model).model == model
    assert record["free_falloff"] == (model.free_falloff if isinstance(model, Spread) else None)
    assert WorstCase.from_dict(record) == case


def test_a_record_of_before_session_8_reads_as_the_fall_off(
    records: dict[str, tuple[WorstCase, dict[str, Any]]],
) -> None:
    """Without ``free_falloff`` (and the model's table) a record was written when the kernel's spread model
    always kept Region II's angular fall-off."""
    _, record = records[repr(Spread(free_falloff=False))]
    old = {k: v for k, v in record.items() if k not in ("free_falloff", "sensor_model")}
    back = WorstCase.from_dict(old)
    assert (back.model, back.free_falloff, back.sensor_model) == ("spread", True, None)
    _, murphy = records[repr(Murphy())]
    older = {k: v for k, v in murphy.items() if k not in ("free_falloff", "sensor_model", "model", "bounded")}
    assert (WorstCase.from_dict(older).model, WorstCase.from_dict(older).free_falloff) == ("murphy", None)


def test_a_bad_record_is_refused_naming_what_is_wrong(records: dict[str, tuple[WorstCase, dict[str, Any]]]) -> None:
    _, record = records[repr(Spread(free_falloff=False))]
    with pytest.raises(ConfigError, match="worst-case record lacks instructions_per_reading, case"):
        WorstCase.from_dict({k: v for k, v in record.items() if k not in ("instructions_per_reading", "case")})
    with pytest.raises(ConfigError, match="is not its model 'spread' with free_falloff True"):
        WorstCase.from_dict({**record, "free_falloff": True})
    with pytest.raises(ConfigError, match="a value is of the wrong type"):
        WorstCase.from_dict({**record, "points": "many"})
    with pytest.raises(ConfigError, match="must be a table, got list"):
        WorstCase.from_dict([])  # type: ignore[arg-type]


def test_merged_counts_keep_the_order_keys_first_appear_in() -> None:
    """Two runs' counts added key by key, in the order of first appearance (not a set's, which follows the hash
    seed: ``rescuemap cpu --json`` would write its tables in another order each run)."""
    from rescuemap.embedded.machine import RunStats
    from rescuemap.embedded.report import _merge

    a = RunStats(10, {"line": 6, "setup": 4}, {"line": 6}, {"add": 10}, {"A": 10}, {"line": 1})
    b = RunStats(5, {"search": 3, "line": 2}, {"search": 3}, {"mov": 5}, {"B": 5}, {"search": 2})
    m = _merge(a, b)
    assert m.cycles == 15
    assert list(m.exclusive.items()) == [("line", 8), ("setup", 4), ("search", 3)]
    assert list(m.by_mnemonic) == ["add", "mov"] and m.calls == {"line": 1, "search": 2}
