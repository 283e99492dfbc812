"""`make test-latest`: the fast tests on the newest releases that pyproject.toml allows, and what differs from the lock.

A throw-away virtual environment is built from `pyproject.toml` alone (no lock, so every dependency resolves to its
newest allowed release), the tests not marked slow run there, and the packages whose versions differ from
`requirements.lock` are listed. It is the early warning before `make lock`: nothing here changes `.venv` or the lock.
Exit status: that of pytest (0 when the newest releases pass).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;#]+)")


def canonical(name: str) -> str:
    """PEP 503 normalised package name (`ruamel.yaml` and `Ruamel_YAML` are both `ruamel-yaml`)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_pins(text: str) -> dict[str, str]:
    """`name==version` lines of a lock file or of `pip freeze` output, by canonical name; other lines ignored."""
    pins: dict[str, str] = {}
    for line in text.splitlines():
        match = _PIN.match(line.strip())
        if match:
            pins[canonical(match.group(1))] = match.group(2)
    return pins


def differences(locked: dict[str, str], latest: dict[str, str]) -> list[str]:
    """One line per package whose version differs, or that only one side holds, sorted by name."""
    lines = []
    for name in sorted(set(locked) | set(latest)):
        old, new = locked.get(name), latest.get(name)
        if old == new:
            continue
        lines.append(f"  {name:<28} {old or '(not locked)':>14} -> {new or '(not installed)'}")
    return lines


def _run(cmd: list[str], **kwargs: object) -> None:
    print("+", " ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, **kwargs)  # type: ignore[call-overload]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lock", type=Path, default=ROOT / "requirements.lock")
    parser.add_argument("--keep", action="store_true", help="keep the throw-away venv (its path is printed)")
    args = parser.parse_args(argv)
    locked = read_pins(args.lock.read_text())
    work = Path(tempfile.mkdtemp(prefix="rescuemap-latest-"))
    venv = work / "venv"
    py = venv / "bin" / "python"
    try:
        uv = shutil.which("uv", path=str(Path(sys.executable).parent)) or shutil.which("uv")
        if uv:
            _run([uv, "venv", "--quiet", "--python", sys.executable, str(venv)])
            _run([uv, "pip", "install", "--quiet", "--python", str(py), "-e", f"{ROOT}[test,lint,bench,dev]"])
        else:
            _run([sys.executable, "-m", "venv", str(venv)])
            _run([str(py), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[test,lint,bench,dev]"])
        freeze = subprocess.run(
            [str(py), "-m", "pip", "freeze", "--all"] if not uv else [uv, "pip", "freeze", "--python", str(py)],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        latest = {k: v for k, v in read_pins(freeze).items() if k != "rescuemap"}
        env = dict(os.environ, NUMBA_CACHE_DIR=str(work / "numba-cache"), RESCUEMAP_UNLOCKED="1")
        status = subprocess.run(
            [str(py), "-m", "pytest", "-q", "-m", "not slow", "-p", "no:cacheprovider"], cwd=ROOT, env=env, check=False
        ).returncode
        diff = differences(locked, latest)
        print()
        print(f"newest allowed releases against {args.lock.name}: {len(diff)} package(s) differ")
        print("\n".join(diff) if diff else "  (none: the lock is current)")
        print(f"fast tests on the newest releases: {'passed' if status == 0 else f'FAILED (pytest exit {status})'}")
        if status == 0 and diff:
            print("next: `make lock` takes these versions, then `make test` on the new lock")
        return status
    finally:
        if args.keep:
            print(f"throw-away venv kept in {venv}")
        else:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
