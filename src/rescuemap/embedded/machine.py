"""The interpreter of the emulated CPU: executes an assembled :class:`Program` and counts what really ran.

One loop (:func:`_execute`) decodes and executes one instruction at a time over the encoded program, with the
instruction memory (the program's arrays) apart from the data memory (one int64 array holding 32-bit
values). It counts one cycle per executed instruction, per instruction address (from which the per-function
counts follow exactly) and, for every function, the cycles spent while it was on the call stack (inclusive).
The same Python function is compiled by numba (``engine="numba"``) or run by CPython as written
(``engine="python"``: the baseline of the benchmark, and a check that the compiled loop counts the same).

Faults stop the machine with a :class:`~rescuemap.errors.MachineError` naming the instruction (source line and
text), the function and, for memory faults, the address: an address outside data memory, a write into the
constant pool, division by zero, the square root of a negative number, return-stack overflow, running past
the last instruction, and the instruction limit (a runaway program).
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from rescuemap._jitcache import kernel
from rescuemap.embedded import isa
from rescuemap.embedded.assembler import Program
from rescuemap.errors import ConfigError, MachineError

__all__ = ["DEFAULT_MAX_CYCLES", "Machine", "RunStats"]

#: Instruction limit of one run unless the caller sets another.
DEFAULT_MAX_CYCLES = 2_000_000_000

OK, LIMIT, BAD_ADDRESS, DIV_ZERO, STACK, NEG_SQRT, RO_WRITE, PAST_END = 0, 1, 2, 3, 4, 5, 6, 7
_MESSAGES = {
    LIMIT: "instruction limit of {limit} cycles reached (a runaway program?)",
    BAD_ADDRESS: "data address {addr} is outside data memory [0, {size})",
    DIV_ZERO: "division by zero",
    STACK: f"return stack overflow (more than {isa.CALL_DEPTH} nested calls)",
    NEG_SQRT: "square root of a negative number ({addr})",
    RO_WRITE: "write to address {addr} in the read-only constant pool",
    PAST_END: "ran past the last instruction (a function without ret?)",
}
I32_MIN = -(1 << 31)
I32_MAX = (1 << 31) - 1
Q = 65536.0
_BY_CODE = {(ins.opcode, ins.cc): ins for ins in isa.INSTRUCTIONS}


def _wrap(x: int) -> int:
    return ((x + 2147483648) & 0xFFFFFFFF) - 2147483648


def _sat(x: int) -> int:
    if x > 2147483647:
        return 2147483647
    if x < -2147483648:
        return -2147483648
    return x


def _sat_round(x: float) -> int:
    if x >= 2147483647.0:
        return 2147483647
    if x <= -2147483648.0:
        return -2147483648
    return math.floor(x + 0.5)


def _isqrt(x: int) -> int:
    s = int(math.sqrt(float(x)))
    while s * s > x:
        s -= 1
    while (s + 1) * (s + 1) <= x:
        s += 1
    return s


def _cond(cc: int, x: int, y: int) -> bool:
    if cc == 0:
        return x == y
    if cc == 1:
        return x != y
    if cc == 2:
        return x > y
    if cc == 3:
        return x >= y
    if cc == 4:
        return x < y
    if cc == 5:
        return x <= y
    return x != 0


def _execute(
    op: NDArray[np.int64],
    cc: NDArray[np.int64],
    operands: NDArray[np.int64],
    function_of: NDArray[np.int64],
    mem: NDArray[np.int64],
    const_lo: int,
    const_hi: int,
    entry: int,
    max_cycles: int,
    counts: NDArray[np.int64],
    inclusive: NDArray[np.int64],
) -> tuple[int, int, int, int]:
    """Run from ``entry`` until halt or fault; returns (status, pc, address, cycles).

    ``counts`` (n,) and ``inclusive`` (n_functions,) are incremented in place.
    """
    n = op.size
    size = mem.size
    depth = isa.CALL_DEPTH
    stack_pc = np.zeros(depth, np.int64)
    stack_f = np.zeros(depth, np.int64)
    stack_t0 = np.zeros(depth, np.int64)
    active = np.zeros(inclusive.size + 1, np.int64)
    sp = 0
    pc = entry
    cycles = 0
    while True:
        if pc < 0 or pc >= n:
            return PAST_END, pc, 0, cycles
        if cycles >= max_cycles:
            return LIMIT, pc, 0, cycles
        o = op[pc]
        counts[pc] += 1
        cycles += 1
        a = operands[pc, 0]
        b = operands[pc, 1]
        c = operands[pc, 2]
        target = -1
        ret_to = pc + 1
        do_ret = False
        if o >= 10:
            if o == isa.MOV:
                mem[a] = mem[b]
            elif o == isa.ADD:
                mem[c] = _wrap(mem[a] + mem[b])
            elif o == isa.SUB:
                mem[c] = _wrap(mem[a] - mem[b])
            elif o == isa.MUL:
                mem[c] = _wrap(mem[a] * mem[b])
            elif o == isa.MULQ:
                mem[c] = _sat((mem[a] * mem[b] + 32768) >> 16)
            elif o == isa.DIVQ:
                y = mem[b]
                if y == 0:
                    return DIV_ZERO, pc, 0, cycles
                x = mem[a] << 16
                if y > 0:
                    mem[c] = _sat((2 * x + y) // (2 * y))
                else:
                    mem[c] = _sat((-2 * x - y) // (-2 * y))
            elif o == isa.DIV or o == isa.REM:
                x = mem[a]
                y = mem[b]
                if y == 0:
                    return DIV_ZERO, pc, 0, cycles
                q = abs(x) // abs(y)
                if (x < 0) != (y < 0):
                    q = -q
                mem[c] = _wrap(q) if o == isa.DIV else _wrap(x - q * y)
            elif o == isa.NEG:
                mem[b] = _wrap(-mem[a])
            elif o == isa.ABS:
                mem[b] = _wrap(abs(mem[a]))
            elif o == isa.MIN:
                mem[c] = min(mem[a], mem[b])
            elif o == isa.MAX:
                mem[c] = max(mem[a], mem[b])
            elif o == isa.AND:
                mem[c] = mem[a] & mem[b]
            elif o == isa.OR:
                mem[c] = mem[a] | mem[b]
            elif o == isa.XOR:
                mem[c] = mem[a] ^ mem[b]
            elif o == isa.SHL:
                mem[c] = _wrap(mem[a] << (mem[b] & 31))
            elif o == isa.SHR:
                mem[c] = mem[a] >> (mem[b] & 31)
            elif o == isa.SQRT or o == isa.SQRTQ:
                x = mem[a]
                if x < 0:
                    return NEG_SQRT, pc, x, cycles
                if o == isa.SQRT:
                    mem[b] = _isqrt(x)
                else:
                    x = x << 16
                    s = _isqrt(x)
                    if x - s * s > s:
                        s += 1
                    mem[b] = s
            elif o == isa.HYP:
                mem[c] = _sat_round(math.hypot(float(mem[a]), float(mem[b])))
            elif o == isa.SIN:
                mem[b] = _sat_round(math.sin(mem[a] / Q) * Q)
            elif o == isa.COS:
                mem[b] = _sat_round(math.cos(mem[a] / Q) * Q)
            elif o == isa.TAN:
                mem[b] = _sat_round(math.tan(mem[a] / Q) * Q)
            elif o == isa.ATAN:
                mem[b] = _sat_round(math.atan(mem[a] / Q) * Q)
            elif o == isa.ATAN2:
                mem[c] = _sat_round(math.atan2(float(mem[a]), float(mem[b])) * Q)
            elif o == isa.MA:
                mem[b] = a
            elif o == isa.MV:
                addr = mem[a]
                if addr < 0 or addr >= size:
                    return BAD_ADDRESS, pc, addr, cycles
                mem[b] = mem[addr]
            elif o == isa.VM:
                addr = mem[b]
                if addr < 0 or addr >= size:
                    return BAD_ADDRESS, pc, addr, cycles
                if const_lo <= addr < const_hi:
                    return RO_WRITE, pc, addr, cycles
                mem[addr] = mem[a]
            pc += 1
            continue
        if o == isa.CALL:
            target = a
        elif o == isa.IF:
            if _cond(cc[pc], mem[a], mem[b]):
                target = c
        elif o == isa.IF2:
            target = c if _cond(cc[pc], mem[a], mem[b]) else operands[pc, 3]
        elif o == isa.WHILE:
            if _cond(cc[pc], mem[a], mem[b]):
                target = c
                ret_to = pc
        elif o == isa.IFR:
            do_ret = _cond(cc[pc], mem[a], mem[b])
        elif o == isa.RET:
            do_ret = True
        elif o == isa.HALT:
            return OK, pc, 0, cycles
        if target >= 0:
            if sp >= depth:
                return STACK, pc, 0, cycles
            f = function_of[target]
            stack_pc[sp] = ret_to
            stack_f[sp] = f
            stack_t0[sp] = cycles
            active[f] += 1
            sp += 1
            pc = target
        elif do_ret:
            if sp == 0:
                return OK, pc, 0, cycles
            sp -= 1
            f = stack_f[sp]
            active[f] -= 1
            if active[f] == 0:
                inclusive[f] += cycles - stack_t0[sp]
            pc = stack_pc[sp]
        else:
            pc += 1


_py_execute = _execute
# The compiled loop is the same code with the helpers bound to their compiled forms.
_jit_globals = dict(globals())
for _helper in (_wrap, _sat, _sat_round, _isqrt, _cond):
    _jit_globals[_helper.__name__] = kernel(_helper, inline="always")
_jit_execute = kernel(types.FunctionType(_execute.__code__, _jit_globals, "_execute"))


@dataclass(frozen=True)
class RunStats:
    """What one run executed.

    Attributes:
        cycles: instructions executed (= clock cycles: one per instruction).
        exclusive: function -> cycles of its own instructions (they sum to ``cycles``; ``""`` holds code
            before the first label).
        inclusive: function -> cycles while it was on the call stack (its callees included; a function
            active twice, by recursion, counts once).
        by_mnemonic: mnemonic -> executed count.
        by_kind: the thesis's instruction type (A, B, C) -> executed count.
        calls: function -> number of calls into it.
    """

    cycles: int
    exclusive: dict[str, int]
    inclusive: dict[str, int]
    by_mnemonic: dict[str, int]
    by_kind: dict[str, int]
    calls: dict[str, int]


class Machine:
    """The emulated CPU with its data memory loaded from a program; the memory persists across runs.

    Raises:
        ConfigError: ``max_cycles`` is not a positive integer.
    """

    def __init__(self, program: Program, *, max_cycles: int = DEFAULT_MAX_CYCLES) -> None:
        if not (isinstance(max_cycles, int) and max_cycles > 0):
            raise ConfigError(f"max_cycles must be a positive integer, got {max_cycles!r}")
        self.program = program
        self.max_cycles = max_cycles
        self.memory: NDArray[np.int64] = program.data.copy()
        self._decode()

    def poke(self, name: str, value: int, offset: int = 0) -> None:
        """Write a 32-bit word into data word ``name`` (+ ``offset`` for an array element).

        Raises:
            ConfigError: ``value`` does not fit a 32-bit word, or ``offset`` is outside ``name``.
            AssemblyError: the program has no data word ``name``.
        """
        if not (-(1 << 31) <= int(value) < (1 << 31)):
            raise ConfigError(f"value {value} for {name!r} does not fit a 32-bit word")
        self.memory[self._addr(name, offset)] = int(value)

    def peek(self, name: str, offset: int = 0) -> int:
        """The 32-bit word at data word ``name`` (+ ``offset``).

        Raises:
            ConfigError: ``offset`` is outside ``name``.
            AssemblyError: the program has no data word ``name``.
        """
        return int(self.memory[self._addr(name, offset)])

    def array(self, name: str, count: int | None = None) -> NDArray[np.int64]:
        """A copy of ``count`` words (default: the declared size) from data word ``name``.

        Raises:
            AssemblyError: the program has no data word ``name``.
        """
        base = self.program.address(name)
        n = self.program.sizes[name] if count is None else count
        return self.memory[base : base + n].copy()

    def _addr(self, name: str, offset: int) -> int:
        base = self.program.address(name)
        if not (0 <= offset < self.program.sizes[name]):
            raise ConfigError(f"offset {offset} is outside {name!r} ({self.program.sizes[name]} words)")
        return base + offset

    def run(
        self,
        entry: str | None = None,
        *,
        max_cycles: int | None = None,
        engine: Literal["numba", "python"] = "numba",
    ) -> RunStats:
        """Execute from function ``entry`` (default: the program's entry) until it halts or returns.

        Raises:
            MachineError: a fault (see the module docstring); memory keeps the state at the fault.
            AssemblyError: the program has no function ``entry``.
        """
        prog = self.program
        start = prog.entry if entry is None else prog.start_of(entry)
        limit = self.max_cycles if max_cycles is None else max_cycles
        counts = np.zeros(prog.op.size, np.int64)
        inclusive = np.zeros(max(len(prog.functions), 1), np.int64)
        fn = _jit_execute if engine == "numba" else _py_execute
        status, pc, addr, cycles = fn(
            prog.op, prog.cc, prog.operands, prog.function_of, self.memory,
            prog.const_lo, prog.const_hi, start, limit, counts, inclusive,
        )  # fmt: skip
        if status != OK:
            self._fault(int(status), int(pc), int(addr), limit)
        return self._stats(int(cycles), counts, inclusive, start)

    def _fault(self, status: int, pc: int, addr: int, limit: int) -> None:
        prog = self.program
        msg = _MESSAGES[status].format(addr=addr, size=self.memory.size, limit=limit)
        if 0 <= pc < prog.op.size:
            fi = int(prog.function_of[pc])
            where = prog.functions[fi] if fi >= 0 else "(before the first label)"
            raise MachineError(f"{prog.source}:{int(prog.lines[pc])}: `{prog.texts[pc]}` in {where}: {msg}")
        raise MachineError(f"{prog.source}: pc {pc}: {msg}")

    def _stats(self, cycles: int, counts: NDArray[np.int64], inclusive: NDArray[np.int64], start: int) -> RunStats:
        prog = self.program
        names = [*prog.functions, ""]
        per_fn = np.bincount(prog.function_of % len(names), weights=counts, minlength=len(names))
        exclusive = {names[i]: int(v) for i, v in enumerate(per_fn) if v}
        incl = {prog.functions[i]: int(v) for i, v in enumerate(inclusive[: len(prog.functions)]) if v}
        entry_fn = int(prog.function_of[start])
        if entry_fn >= 0:
            incl[prog.functions[entry_fn]] = cycles
        # Per mnemonic and per kind with one bincount each (a loop over the executed addresses cost a raster of
        # 10,000 readings most of its time); keys in the order of their first executed address, as that loop's.
        executed = np.flatnonzero(counts)
        mnemonics = self._tally(self._mnemonic_of, self._mnemonic_names, counts, executed)
        kinds = self._tally(self._kind_of, self._kind_names, counts, executed)
        # Entries into f = executions of its first instruction (our programs never fall into a label).
        calls = {f: int(counts[s]) for s, f in zip(prog.starts, prog.functions, strict=True) if counts[s]}
        return RunStats(cycles, exclusive, incl, mnemonics, kinds, calls)

    @staticmethod
    def _tally(
        of_pc: NDArray[np.int64], names: list[str], counts: NDArray[np.int64], executed: NDArray[np.int64]
    ) -> dict[str, int]:
        totals = np.bincount(of_pc, weights=counts, minlength=len(names))
        ids, first = np.unique(of_pc[executed], return_index=True)
        return {names[i]: int(totals[i]) for i in ids[np.argsort(first, kind="stable")]}

    def _decode(self) -> None:
        """Each address's mnemonic and instruction kind as small integers, once a machine."""
        prog = self.program
        mnemonic: dict[str, int] = {}
        kind: dict[str, int] = {}
        m_of = np.empty(prog.op.size, np.int64)
        k_of = np.empty(prog.op.size, np.int64)
        for pc in range(prog.op.size):
            ins = _BY_CODE[(int(prog.op[pc]), int(prog.cc[pc]))]
            m_of[pc] = mnemonic.setdefault(ins.mnemonic, len(mnemonic))
            k_of[pc] = kind.setdefault(ins.kind, len(kind))
        self._mnemonic_of, self._mnemonic_names = m_of, list(mnemonic)
        self._kind_of, self._kind_names = k_of, list(kind)
