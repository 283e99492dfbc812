"""Helpers shared by the sub-command modules: progress bars, JSON output, degree parsing."""

from __future__ import annotations

import json
import sys
from typing import Any

from tqdm import tqdm

__all__ = ["print_json", "progress"]


def progress(total: int, desc: str, unit: str = "reading", *, disable: bool = False) -> Any:
    """A progress bar on stderr with counts, rate and time left."""
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, disable=disable, dynamic_ncols=True)


def print_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout."""
    json.dump(obj, sys.stdout, indent=2, sort_keys=False)
    sys.stdout.write("\n")
