"""The errors contract: a public function or method that raises one of the project's errors says so.

For every module of the package, the source of each public function and of each public method of a public
class (names without a leading underscore) is read as a syntax tree; every ``raise`` of a class of
:mod:`rescuemap.errors` in it must be named by an entry of the docstring's Google-style ``Raises:`` section.
Only direct raises are found: what a function raises through its callees is its author's to document, and
the docstrings of this package do so where it is part of the contract.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import re
import textwrap
from pathlib import Path

import pytest

import rescuemap
from rescuemap import errors

#: Module prefixes whose owners have not yet given their raises a ``Raises:`` section (issue 12, item 8);
#: their modules are skipped, by name. Empty it once their work is merged.
NOT_YET: tuple[str, ...] = ()

ERROR_NAMES = frozenset(errors.__all__)
_ENTRY = re.compile(r"(\w+)\s*:")


def _module_names() -> list[str]:
    """``rescuemap`` and every module below it, but ``__main__`` modules (importing one runs the CLI)."""
    # A package that fails to import is still listed (its subpackages are not): its own test then skips if
    # something is missing, or fails with the error.
    found = pkgutil.walk_packages(rescuemap.__path__, "rescuemap.", onerror=lambda name: None)
    return ["rescuemap", *sorted(m.name for m in found if not m.name.endswith(".__main__"))]


MODULES = _module_names()


def _not_yet(module: str) -> str | None:
    """The prefix of :data:`NOT_YET` that ``module`` falls under, if any."""
    return next((p for p in NOT_YET if module == p or module.startswith(p + ".")), None)


def _raised(node: ast.AST) -> list[str]:
    """Names of the project's error classes raised in ``node`` (its nested functions included), sorted."""
    names = set()
    for sub in ast.walk(node):
        if isinstance(sub, ast.Raise) and sub.exc is not None:
            exc = sub.exc.func if isinstance(sub.exc, ast.Call) else sub.exc
            name = exc.attr if isinstance(exc, ast.Attribute) else getattr(exc, "id", None)
            if name in ERROR_NAMES:
                names.add(name)
    return sorted(names)


def _documented(doc: str | None) -> set[str]:
    """Error classes named by the entries of the ``Raises:`` section of a (cleaned) docstring.

    An entry is a line at the indentation of the section's first line that starts ``Name:``; deeper lines
    continue an entry, a line back at the docstring's margin ends the section.
    """
    names: set[str] = set()
    inside = False
    indent: int | None = None
    for line in (doc or "").splitlines():
        if line.strip() == "Raises:":
            inside, indent = True, None
        elif not inside or not line.strip():
            continue
        elif not line[0].isspace():
            inside = False
        else:
            depth = len(line) - len(line.lstrip())
            indent = depth if indent is None else indent
            if depth == indent and (m := _ENTRY.match(line.lstrip())):
                names.add(m.group(1))
    return names


def offenders(source: str, module: str) -> list[str]:
    """``module.qualname raises X`` for every raise in ``source`` that its public function's docstring omits."""
    tree = ast.parse(source)
    functions: list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]] = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            functions.append((node.name, node))
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            functions.extend(
                (f"{node.name}.{item.name}", item)
                for item in node.body
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef)
            )
    out: list[str] = []
    for qualname, fn in functions:
        if fn.name.startswith("_"):
            continue
        missing = [n for n in _raised(fn) if n not in _documented(ast.get_docstring(fn))]
        out.extend(f"{module}.{qualname} raises {n} (line {fn.lineno}) without a Raises: entry" for n in missing)
    return out


@pytest.mark.parametrize("name", MODULES)
def test_public_raises_are_documented(name: str) -> None:
    prefix = _not_yet(name)
    if prefix is not None:
        pytest.skip(f"{name}: its owner documents its raises ({prefix} is in NOT_YET)")
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as err:
        if err.name is None or err.name.split(".")[0] == "rescuemap":
            raise  # a module of ours that is missing is a fault, not an absent dependency
        pytest.skip(f"{name}: importing it needs {err.name}, which is missing")
    path = Path(inspect.getfile(module))  # read whole: inspect.getsource refuses an empty __init__.py
    found = offenders(path.read_text(encoding="utf-8"), name)
    assert not found, "public functions raise errors their docstrings do not name:\n" + "\n".join(found)


def test_not_yet_names_modules_of_the_package() -> None:
    stale = [p for p in NOT_YET if not any(m == p or m.startswith(p + ".") for m in MODULES)]
    assert not stale, f"NOT_YET lists prefixes that match no module: {stale}"


def test_the_check_finds_what_a_docstring_omits() -> None:
    source = textwrap.dedent('''
        def documented(x):
            """Doc.

            Raises:
                ConfigError: ``x`` is bad; a continuation line
                    that says more: is not an entry.
            """
            if x:
                raise ConfigError("x")

        def continued(x):
            """Doc.

            Raises:
                ConfigError: ``x`` is bad, in the way
                    ArrayError: would be, an entry's continuation, not an entry.
            """
            if x:
                raise ConfigError("x")
            raise ArrayError("y")

        def half(x):
            """Doc.

            Raises:
                ConfigError: ``x`` is bad.

            Returns: ArrayError is named here, outside the section.
            """
            if x:
                raise ConfigError("x")
            raise errors.ArrayError("y") from None

        def nested():
            """No section."""
            def inner():
                raise PoseError("p")
            raise ValueError("not ours")

        def _private():
            raise ConfigError("z")

        class Public:
            def method(self):
                """No section."""
                raise MachineError("m")

            def _helper(self):
                raise MachineError("m")

        class _Private:
            def method(self):
                raise MachineError("m")
    ''')
    assert offenders(source, "m") == [
        "m.continued raises ArrayError (line 12) without a Raises: entry",
        "m.half raises ArrayError (line 23) without a Raises: entry",
        "m.nested raises PoseError (line 35) without a Raises: entry",
        "m.Public.method raises MachineError (line 45) without a Raises: entry",
    ]
