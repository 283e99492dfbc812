"""The ``rescuemap`` command: the only place that prints and sets exit codes.

Each sub-command lives in a module of this package that defines ``register(subparsers)``, each command group
one file; :data:`COMMANDS` names each command's module, so that a command imports its own module only and
starts without the others' dependencies (the simulator, matplotlib, the viewer's server). Help without a
command, and a command no module has, load them all (discovered, so that a new module's commands are listed
even before the table knows them). Exit codes: 0 success, 1 a user error (one line, no traceback unless
``--debug``; an ``OSError`` too, as the OS's reason and the path), 2 usage.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys
from collections.abc import Sequence

from rescuemap import __version__
from rescuemap.errors import RescuemapError

__all__ = ["COMMANDS", "build_parser", "main"]

#: Each command's module in this package (``tests/cli/test_main.py`` checks it against what the modules register).
COMMANDS: dict[str, str] = {
    "analyze": "analyze", "arena": "arena", "calibrate": "calibrate", "config": "experiment", "cpu": "cpu",
    "demo": "demo", "evaluate": "experiment", "experiment": "experiment", "export": "export", "import": "export",
    "live": "live", "map-bag": "bags", "record": "bags", "snapshot": "view", "sweep": "sweep", "view": "view",
}  # fmt: skip


def command_modules() -> list[str]:
    """The sub-command modules of this package, discovered (private ``_`` modules left out), sorted."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def _command_of(argv: Sequence[str]) -> str | None:
    """The command ``argv`` names: its first word that is not an option (the top level's options take no
    value), or None."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser, with the module of ``command`` registered if :data:`COMMANDS` knows it, else every
    sub-command module of this package."""
    parser = argparse.ArgumentParser(
        prog="rescuemap",
        description="Probabilistic 3D maps of disaster sites from a sonar and an IR on a pan-tilt unit.",
    )
    parser.add_argument("--version", action="version", version=f"rescuemap {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    names = [COMMANDS[command]] if command in COMMANDS else command_modules()
    for name in names:
        importlib.import_module(f"{__name__}.{name}").register(sub)
    return parser


def _one_line(text: str) -> str:
    return re.sub(r"\s*\n\s*", " ", text.strip())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(_command_of(argv))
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
        # One line, whatever a library (numpy's header parser, zlib) put in the message it carries.
        print(f"rescuemap: error: {_one_line(str(err))}", file=sys.stderr)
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
