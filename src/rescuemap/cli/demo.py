"""``rescuemap demo``: what ``make demo`` runs, the thesis's experiment in full with its report."""

from __future__ import annotations

import argparse
from typing import Any

from .experiment import _experiment_args, run_cli_experiment

__all__ = ["register"]


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "demo",
        help="run the full experiment with its report (what 'make demo' does)",
        description="The thesis's experiment in full (3 positions x 3 sensors x 3 methods, ideal and noisy, "
        "0.02 m voxels, plus the bounded-model variants) and its report; --resume goes on after an interruption.",
    )
    _experiment_args(p)
    p.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    return run_cli_experiment(args)
