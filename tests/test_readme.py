"""The README's library example runs as it is written (issue 12: the public API keeps working)."""

from __future__ import annotations

import os
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_library_example_runs(tmp_path: Path) -> None:
    text = README.read_text(encoding="utf-8")
    tour = text[text.index("As a library:") :]
    code = re.search(r"```python\n(.*?)```", tour, flags=re.S)
    assert code is not None, "the README has no python block after 'As a library:'"
    cwd = os.getcwd()
    os.chdir(tmp_path)  # it saves map.npz where it runs
    try:
        namespace: dict[str, object] = {}
        exec(compile(code.group(1), "README.md", "exec"), namespace)
    finally:
        os.chdir(cwd)
    assert (tmp_path / "map.npz").is_file()
    assert len(namespace["m"]) > 0  # type: ignore[arg-type]
