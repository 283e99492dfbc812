"""The environment the two commands build holds exactly the lock, and the lock covers what pyproject.toml asks."""

from __future__ import annotations

import importlib.metadata as md
import os
import sys
import tomllib
from pathlib import Path

import pytest
from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tools"))
from latest import canonical, differences, read_pins  # noqa: E402

LOCK = ROOT / "requirements.lock"
# tools/latest.py runs the tests on the newest releases on purpose: there the venv differs from the lock.
_UNLOCKED = os.environ.get("RESCUEMAP_UNLOCKED") == "1"


def _pyproject_requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        reqs.extend(extra)
    return [Requirement(r) for r in reqs]


def test_the_lock_pins_every_requirement_within_its_bounds() -> None:
    pins = read_pins(LOCK.read_text())
    assert len(pins) > 20
    for req in _pyproject_requirements():
        name = canonical(req.name)
        assert name in pins, f"{req.name} is in pyproject.toml but not in requirements.lock (run `make lock`)"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"requirements.lock pins {name}=={pins[name]}, outside pyproject.toml's {req} (run `make lock`)"
        )


def test_mujoco_is_locked_at_4_1_or_newer() -> None:
    major, minor = (int(x) for x in read_pins(LOCK.read_text())["mujoco"].split(".")[:2])
    assert (major, minor) >= (4, 1)


@pytest.mark.skipif(_UNLOCKED, reason="make test-latest runs on the newest releases, not the lock")
def test_the_venv_holds_exactly_the_locked_versions() -> None:
    wrong = []
    for name, version in read_pins(LOCK.read_text()).items():
        try:
            installed = md.version(name)
        except md.PackageNotFoundError:
            installed = "(not installed)"
        if installed != version:
            wrong.append(f"{name}: locked {version}, installed {installed}")
    assert not wrong, "the venv differs from requirements.lock (rebuild it: rm -r .venv && make test): " + "; ".join(
        wrong
    )


def test_read_pins_and_differences() -> None:
    text = "# header\nnumpy==2.4.6\n    # via scipy\nRuamel.YAML==0.19.1 ; python_version >= '3.11'\n-e .\n"
    pins = read_pins(text)
    assert pins == {"numpy": "2.4.6", "ruamel-yaml": "0.19.1"}
    diff = differences(pins, {"numpy": "2.5.0", "ruamel-yaml": "0.19.1", "tqdm": "4.70.2"})
    assert len(diff) == 2
    assert "numpy" in diff[0] and "2.4.6" in diff[0] and "2.5.0" in diff[0]
    assert "tqdm" in diff[1] and "(not locked)" in diff[1]
    assert differences(pins, pins) == []
