"""The ``rescuemap`` command: the only place that prints and sets exit codes.

Each sub-command lives in a module of this package that defines ``register(subparsers)``; modules are found
by discovery so that each command group is one file. Exit codes: 0 success, 1 a user error (one line, no
traceback unless ``--debug``; an ``OSError`` too, as the OS's reason and the path), 2 usage.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
from collections.abc import Sequence

from rescuemap import __version__
from rescuemap.errors import RescuemapError

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser, with every sub-command module of this package registered."""
    parser = argparse.ArgumentParser(
        prog="rescuemap",
        description="Probabilistic 3D maps of disaster sites from a sonar and an IR on a pan-tilt unit.",
    )
    parser.add_argument("--version", action="version", version=f"rescuemap {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        code = args.func(args)
        sys.stdout.flush()  # inside the net: a reader that went away (| head) is found here
    except BrokenPipeError:
        # The reader of our output closed it (``| head -1``): not an error of ours. Python would complain again
        # when it flushes stdout at exit, so stdout goes to /dev/null first.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports a command killed by it
    except RescuemapError as err:
        if args.debug:
            raise
        print(f"rescuemap: error: {err}", file=sys.stderr)
        return 1
    except OSError as err:  # the OS refused (a full disk, a folder that refuses): what and where, in one line
        if args.debug:
            raise
        where = f"{err.filename}: " if err.filename else ""
        print(f"rescuemap: error: {where}{err.strerror or err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("rescuemap: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
