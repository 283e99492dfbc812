"""Assembler for the emulated CPU's text syntax (thesis 3.5.1; instruction set in :mod:`.isa`).

Syntax, one statement a line:

* ``name:`` a label; every label is a function (the machine has no jumps). An instruction may follow it on
  the same line (``sum1: add a i t1``).
* an instruction: the mnemonic, then its operands separated by spaces, destination last.
* ``; comment`` (or ``# comment``) to the end of the line.
* directives (ours; the thesis's Annex B is lost):

  - ``.word name v0 v1 ...`` one or more words at consecutive addresses; ``name`` is the first (an array).
  - ``.space name n [fill]`` ``n`` words of ``fill`` (default 0).
  - ``.var a b c`` one word each, initial value 0.
  - ``.const NAME value`` an assembly-time constant, usable wherever a literal is; the caller of
    :func:`assemble` may override it (``defines``) to size arrays or set parameters.
  - ``.strict`` from here on a name that is not declared is an error (otherwise, as in the thesis's
    examples, a variable is **allocated on first use**, one word of initial value 0).

Literals: decimal or ``0x`` hexadecimal integers (``-3``, ``0x10``), and Q16.16 reals with a ``q`` suffix
(``0.98q`` is ``round(0.98 * 65536)``), and sums of
them and of ``.const`` names (``CAP+2``). A literal operand is placed in a read-only constant pool in data
memory (one word per distinct value), so that every operand is a data address as in the thesis's machine; writing to
a literal is an error.

Data memory layout: the peripherals (:mod:`.peripherals`) at 0 .., then declared words in the order of the
source, then variables allocated on first use, then the constant pool.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from rescuemap.embedded.fixedpoint import INT32_MAX, INT32_MIN, ONE
from rescuemap.embedded.isa import Instruction, by_mnemonic
from rescuemap.embedded.peripherals import PERIPHERALS
from rescuemap.errors import AssemblyError

__all__ = ["Program", "assemble"]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*$")
_INT = re.compile(r"[+-]?(0x[0-9A-Fa-f]+|[0-9]+)$")
_SUM = re.compile(r"(?<=[0-9A-Za-z_.])(?<![0-9][eE])([+-])")
_QREAL = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?q$")


@dataclass(frozen=True)
class Program:
    """An assembled program: encoded instructions, initial data memory and the symbol tables.

    Attributes:
        op, cc, operands: (n,), (n,), (n, 4) int64: opcode, condition code and operands of each instruction
            (a data address, or a function's start for ``f`` operands; unused slots are 0).
        data: (m,) int64 initial data memory (int32 values), peripherals included.
        symbols: data name -> address; ``sizes``: data name -> number of words.
        functions: function names in source order; ``starts``: their first instruction.
        function_of: (n,) int64, the function each instruction belongs to (index into ``functions``; -1
            before the first label).
        lines: (n,) int64 source line of each instruction; ``texts``: its source text.
        const_lo, const_hi: the read-only constant pool is data[const_lo:const_hi].
        entry: first instruction executed by default (label ``main`` if any, else 0).
        source: the name of the source, for messages.
    """

    op: NDArray[np.int64]
    cc: NDArray[np.int64]
    operands: NDArray[np.int64]
    data: NDArray[np.int64]
    symbols: dict[str, int]
    sizes: dict[str, int]
    functions: tuple[str, ...]
    starts: tuple[int, ...]
    function_of: NDArray[np.int64]
    lines: NDArray[np.int64]
    texts: tuple[str, ...]
    const_lo: int
    const_hi: int
    entry: int
    source: str = "<asm>"
    constants: dict[str, int] = field(default_factory=dict)

    def start_of(self, function: str) -> int:
        """First instruction of ``function``.

        Raises:
            AssemblyError: the program has no function named ``function``.
        """
        try:
            return self.starts[self.functions.index(function)]
        except ValueError:
            raise AssemblyError(f"{self.source}: no function named {function!r}") from None

    def address(self, name: str) -> int:
        """Data address of ``name``.

        Raises:
            AssemblyError: the program has no data word named ``name``.
        """
        try:
            return self.symbols[name]
        except KeyError:
            raise AssemblyError(f"{self.source}: no data word named {name!r}") from None

    @property
    def data_words(self) -> int:
        """Words of data memory the program uses (peripherals, variables, arrays and constants)."""
        return int(self.data.size)


@dataclass
class _State:
    source: str
    defines: dict[str, int]
    consts: dict[str, int] = field(default_factory=dict)
    labels: dict[str, int] = field(default_factory=dict)
    label_lines: dict[str, int] = field(default_factory=dict)
    data_names: list[str] = field(default_factory=list)
    data_values: dict[str, list[int]] = field(default_factory=dict)
    declared_line: dict[str, int] = field(default_factory=dict)

    def err(self, line: int, msg: str) -> AssemblyError:
        return AssemblyError(f"{self.source}:{line}: {msg}")


def _strip(raw: str) -> str:
    for mark in (";", "#"):
        pos = raw.find(mark)
        if pos >= 0:
            raw = raw[:pos]
    return raw.strip()


def _literal(st: _State, token: str, line: int) -> int | None:
    """Value of a literal, a constant, or a sum of them (``CAP+2``), or None for any other name."""
    parts = _SUM.split(token)
    if len(parts) > 1 and parts[0]:
        total = 0
        sign = 1
        for part in parts:
            if part in ("+", "-"):
                sign = 1 if part == "+" else -1
                continue
            v = _literal(st, part, line)
            if v is None:
                raise st.err(line, f"{part!r} in {token!r} is not a number or a .const")
            total += sign * v
        return _check32(st, token, total, line)
    return _term(st, token, line)


def _check32(st: _State, token: str, value: int, line: int) -> int:
    if not (INT32_MIN <= value <= INT32_MAX):
        raise st.err(line, f"literal {token} does not fit a 32-bit word")
    return value


def _term(st: _State, token: str, line: int) -> int | None:
    if _INT.match(token):
        value = int(token, 0)
    elif _QREAL.match(token):
        value = round(float(token[:-1]) * ONE)
    elif token in st.consts:
        return st.consts[token]
    else:
        return None
    return _check32(st, token, value, line)


def _value(st: _State, token: str, line: int) -> int:
    v = _literal(st, token, line)
    if v is None:
        raise st.err(line, f"{token!r} is not a number or a .const")
    return v


def _declare(st: _State, name: str, values: list[int], line: int) -> None:
    if not _NAME.match(name) or _literal(st, name, line) is not None:
        raise st.err(line, f"bad data name {name!r}")
    if name in st.data_values or name in _PERIPHERAL_NAMES:
        raise st.err(line, f"data word {name!r} is declared twice (first on line {st.declared_line.get(name)})")
    st.data_names.append(name)
    st.data_values[name] = values
    st.declared_line[name] = line


_PERIPHERAL_NAMES = {p.name for p in PERIPHERALS}


def _directive(st: _State, words: list[str], line: int, strict: list[bool]) -> None:
    d, args = words[0], words[1:]
    if d == ".const":
        if len(args) != 2:
            raise st.err(line, ".const takes a name and a value")
        name = args[0]
        if not _NAME.match(name):
            raise st.err(line, f"bad constant name {name!r}")
        st.consts[name] = st.defines[name] if name in st.defines else _value(st, args[1], line)
    elif d == ".word":
        if len(args) < 2:
            raise st.err(line, ".word takes a name and at least one value")
        _declare(st, args[0], [_value(st, a, line) for a in args[1:]], line)
    elif d == ".space":
        if len(args) not in (2, 3):
            raise st.err(line, ".space takes a name, a count and an optional fill value")
        n = _value(st, args[1], line)
        if not (1 <= n <= 1 << 26):
            raise st.err(line, f".space count must be within [1, {1 << 26}], got {n}")
        fill = _value(st, args[2], line) if len(args) == 3 else 0
        _declare(st, args[0], [fill] * n, line)
    elif d == ".var":
        if not args:
            raise st.err(line, ".var takes at least one name")
        for name in args:
            _declare(st, name, [0], line)
    elif d == ".strict":
        if args:
            raise st.err(line, ".strict takes no operands")
        strict[0] = True
    else:
        raise st.err(line, f"unknown directive {d!r}")


def _split_label(st: _State, text: str, line: int) -> tuple[str | None, str]:
    m = re.match(r"([A-Za-z_][A-Za-z0-9_.]*)\s*:\s*(.*)$", text)
    if not m:
        return None, text
    return m.group(1), m.group(2)


def assemble(text: str, *, source: str = "<asm>", defines: dict[str, int] | None = None) -> Program:
    """Assemble program ``text``.

    ``defines`` override ``.const`` values of the source by name (an unknown name is an error).

    Raises:
        AssemblyError: the first fault of the program (a bad directive, operand, literal or name, a name defined
            twice, an undefined label, a define no ``.const`` has, no instruction at all), with its source
            line where it has one.
    """
    st = _State(source=source, defines=dict(defines or {}))
    strict = [False]
    statements: list[tuple[int, list[str], str, bool]] = []
    # Pass 1: labels, directives, the list of instructions.
    for n, raw in enumerate(text.splitlines(), start=1):
        body = _strip(raw)
        if not body:
            continue
        label, body = _split_label(st, body, n)
        if label is not None:
            if label in st.labels:
                raise st.err(n, f"label {label!r} defined twice (first on line {st.label_lines[label]})")
            st.labels[label] = len(statements)
            st.label_lines[label] = n
        if not body:
            continue
        words = body.split()
        if words[0].startswith("."):
            if label is not None:
                raise st.err(n, "a label cannot name a directive")
            _directive(st, words, n, strict)
            continue
        statements.append((n, words, body, strict[0]))
    unknown = set(st.defines) - set(st.consts)
    if unknown:
        raise AssemblyError(f"{source}: defines name no .const of the program: {', '.join(sorted(unknown))}")
    for name, line in st.label_lines.items():
        if name in st.data_values or name in _PERIPHERAL_NAMES:
            raise st.err(line, f"{name!r} is both a label and a data word")
    # Pass 2: encode.
    auto: list[str] = []
    pool: dict[int, int] = {}
    encoded: list[tuple[Instruction, list[tuple[str, object]]]] = []
    for n, words, _body, is_strict in statements:
        ins = by_mnemonic(words[0])
        if ins is None:
            raise st.err(n, f"unknown instruction {words[0]!r}")
        args = words[1:]
        if len(args) != len(ins.operands):
            raise st.err(n, f"{ins.mnemonic} takes {len(ins.operands)} operand(s) ({ins.syntax}), got {len(args)}")
        ops: list[tuple[str, object]] = []
        for kind, tok in zip(ins.operands, args, strict=True):
            if kind == "f":
                if tok not in st.labels:
                    raise st.err(n, f"undefined label {tok!r}")
                ops.append(("f", tok))
                continue
            lit = _literal(st, tok, n)
            if lit is not None:
                if kind != "r":
                    what = "be written" if kind == "w" else "have its address taken"
                    raise st.err(n, f"operand {tok!r} of {ins.mnemonic} is a literal and cannot {what}")
                pool.setdefault(lit, len(pool))
                ops.append(("k", lit))
                continue
            if not _NAME.match(tok):
                raise st.err(n, f"bad operand {tok!r}")
            if tok in st.labels:
                raise st.err(n, f"{tok!r} is a function label, not a data word")
            if tok not in st.data_values and tok not in _PERIPHERAL_NAMES and tok not in auto:
                if is_strict:
                    raise st.err(n, f"undeclared variable {tok!r} (.strict is on)")
                auto.append(tok)
            ops.append(("d", tok))
        encoded.append((ins, ops))
    # Layout.
    symbols = {p.name: p.address for p in PERIPHERALS}
    sizes = {p.name: 1 for p in PERIPHERALS}
    data: list[int] = [0] * len(PERIPHERALS)
    for name in [*st.data_names, *auto]:
        values = st.data_values.get(name, [0])
        symbols[name] = len(data)
        sizes[name] = len(values)
        data.extend(values)
    const_lo = len(data)
    const_addr = {}
    for value in sorted(pool, key=pool.__getitem__):
        const_addr[value] = len(data)
        data.append(value)
    const_hi = len(data)
    functions = tuple(sorted(st.labels, key=lambda k: (st.labels[k], st.label_lines[k])))
    starts = tuple(st.labels[f] for f in functions)
    count = len(encoded)
    op = np.zeros(count, np.int64)
    cc = np.full(count, -1, np.int64)
    operands = np.zeros((count, 4), np.int64)
    function_of = np.full(count, -1, np.int64)
    for fi, s in enumerate(starts):
        function_of[s:] = fi
    for pc, (ins, ops) in enumerate(encoded):
        op[pc] = ins.opcode
        cc[pc] = ins.cc
        refs: list[int] = []
        for kind, ref in ops:
            if kind == "f":
                refs.append(st.labels[str(ref)])
            elif kind == "k":
                refs.append(const_addr[int(str(ref))])
            else:
                refs.append(symbols[str(ref)])
        if ins.cc == 6:  # single-operand condition: b := a, so the interpreter needs no special case
            refs.insert(1, refs[0])
        operands[pc, : len(refs)] = refs
    entry = st.labels.get("main", 0)
    if count == 0:
        raise AssemblyError(f"{source}: the program has no instructions")
    return Program(
        op=op,
        cc=cc,
        operands=operands,
        data=np.asarray(data, np.int64),
        symbols=symbols,
        sizes=sizes,
        functions=functions,
        starts=starts,
        function_of=function_of,
        lines=np.asarray([s[0] for s in statements], np.int64),
        texts=tuple(s[2] for s in statements),
        const_lo=const_lo,
        const_hi=const_hi,
        entry=entry,
        source=source,
        constants=dict(st.consts),
    )
