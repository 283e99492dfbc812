"""The interpreter: the thesis's example programs with hand-counted cycles, arithmetic semantics, faults, and
the compiled loop against the same loop run by CPython."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rescuemap.embedded.assembler import assemble
from rescuemap.embedded.machine import Machine
from rescuemap.embedded.peripherals import PERIPHERALS
from rescuemap.errors import AssemblyError, ConfigError, MachineError

FACTORIAL = """
.word n 6
main:
mov r 1
mov t n
wg t 1 factorial
halt
factorial:
mul r t r
sub t 1 t
ret
"""

ARRAY_SUM = """
.word v0 5 7 9 11
.word n 4
main: ma v0 a
mov i 0
mov s 0
wl i n sum1
halt
sum1: add a i t1
mv t1 t2
add s t2 s
add i 1 i
ret
"""

LINKED_LIST_SUM = """
.word list0 10 3 67 9
.word index0 2 3 -1 0
.word first 1
main:
mov s 0
ma list0 list
ma index0 index
mov i first
wge i 0 sum1
halt
sum1: add list i t
mv t a
add s a s
add index i t
mv t i
ret
"""


@pytest.mark.parametrize("engine", ["numba", "python"])
def test_factorial_by_wg_figure_28(engine: str) -> None:
    m = Machine(assemble(FACTORIAL))
    stats = m.run(engine=engine)  # type: ignore[arg-type]
    assert m.peek("r") == 720
    # By hand: main = mov, mov, 6 tests of wg (t = 6..2 true, t = 1 false), halt = 9;
    # factorial = 5 calls x (mul, sub, ret) = 15.
    assert stats.cycles == 24
    assert stats.exclusive == {"main": 9, "factorial": 15}
    assert stats.inclusive == {"main": 24, "factorial": 15}
    assert stats.calls["factorial"] == 5
    assert stats.by_mnemonic == {"mov": 2, "wg": 6, "halt": 1, "mul": 5, "sub": 5, "ret": 5}
    assert stats.by_kind == {"A": 12, "B": 12}


def test_array_sum_figure_29() -> None:
    m = Machine(assemble(ARRAY_SUM))
    stats = m.run()
    assert m.peek("s") == 5 + 7 + 9 + 11
    # main: ma, mov, mov, 5 tests of wl, halt = 9; sum1: 4 calls x 5 = 20.
    assert stats.cycles == 29
    assert stats.exclusive == {"main": 9, "sum1": 20}


def test_linked_list_sum_figures_30_to_32() -> None:
    m = Machine(assemble(LINKED_LIST_SUM))
    stats = m.run()
    # first = 1: list[1] = 3 -> index 3: 9 -> index 0: 10 -> index 2: 67 -> index -1.
    assert m.peek("s") == 3 + 9 + 10 + 67
    # main: mov, ma, ma, mov, 5 tests of wge, halt = 10; sum1: 4 calls x 6 = 24.
    assert stats.cycles == 34


def test_figure_26_add_then_sine() -> None:
    m = Machine(assemble(".word a 0.5q\n.word b 1q\nmain: add a b c\nsin c d\nhalt\n"))
    m.run()
    assert m.peek("c") == 98304
    assert m.peek("d") == round(math.sin(1.5) * 65536)


@pytest.mark.parametrize(("a", "b", "c"), [(7, 3, 4), (2, 5, 3), (4, 4, 0)])
def test_figure_27_two_target_if(a: int, b: int, c: int) -> None:
    src = f".word a {a}\n.word b {b}\nmain: ifge2 a b add1 add2\nhalt\n"
    src += "add1: sub a b c\nret\nadd2: sub b a c\nret\n"
    m = Machine(assemble(src))
    stats = m.run()
    assert m.peek("c") == c
    assert stats.cycles == 4  # ifge2, sub, ret, halt


def test_return_forms_and_single_operand_conditions() -> None:
    src = """
main: mov x 3
ift x f
iflr x 0
wt x g
halt
f: mov y 1
ret
g: sub x 1 x
ret
"""
    m = Machine(assemble(src))
    m.run()
    assert m.peek("y") == 1
    assert m.peek("x") == 0


def _arith(expr: str, **values: int) -> int:
    decl = "".join(f".word {k} {v}\n" for k, v in values.items())
    m = Machine(assemble(f"{decl}main: {expr}\nhalt\n"))
    m.run()
    return m.peek("c")


def test_integer_division_and_remainder_follow_c() -> None:
    assert _arith("div a b c", a=-7, b=2) == -3
    assert _arith("rem a b c", a=-7, b=2) == -1
    assert _arith("div a b c", a=7, b=-2) == -3
    assert _arith("rem a b c", a=7, b=-2) == 1


def test_wrapping_and_shifts() -> None:
    assert _arith("add a b c", a=2**31 - 1, b=1) == -(2**31)
    assert _arith("mul a b c", a=65536, b=65536) == 0
    assert _arith("shr a b c", a=-5, b=1) == -3
    assert _arith("shl a b c", a=1, b=31) == -(2**31)


def test_fixed_point_rounding_and_saturation() -> None:
    assert _arith("mulq a b c", a=3, b=32768) == 2  # 1.5 rounds up
    assert _arith("mulq a b c", a=-3, b=32768) == -1  # -1.5 rounds towards +inf
    assert _arith("mulq a b c", a=2**30, b=2**30) == 2**31 - 1
    assert _arith("divq a b c", a=1, b=3) == 21845  # 65536 / 3 = 21845.33
    assert _arith("divq a b c", a=2, b=3) == 43691  # 43690.67
    assert _arith("divq a b c", a=2**30, b=1) == 2**31 - 1
    assert _arith("hyp a b c", a=3, b=4) == 5
    assert _arith("atan2 a b c", a=1, b=1) == round(math.pi / 4 * 65536)


def test_square_roots() -> None:
    m = Machine(assemble(".word a 17\n.word b 2q\nmain: sqrt a c\nsqrtq b d\nhalt\n"))
    m.run()
    assert m.peek("c") == 4
    assert m.peek("d") == round(math.sqrt(2.0) * 65536)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (".word z 0\nmain: div 1 z c\nhalt\n", r"<asm>:2: `div 1 z c` in main: division by zero"),
        (".word z 0\nmain: divq 1 z c\nhalt\n", r"`divq 1 z c` in main: division by zero"),
        (
            "main: mov p 999999\nmv p v\nhalt\n",
            r"`mv p v` in main: data address 999999 is outside data memory",
        ),
        ("main: mov p -1\nvm 3 p\nhalt\n", r"`vm 3 p` in main: data address -1 is outside"),
        ("main: ma k p\nadd p 0 p\nmov k 7\nhalt\n", None),
        ("main: mov x -4\nsqrt x y\nhalt\n", r"`sqrt x y` in main: square root of a negative number \(-4\)"),
        ("main: call f\nhalt\nf: call f\nret\n", r"`call f` in f: return stack overflow"),
        ("main: wt 1 f\nhalt\nf: ret\n", r"`wt 1 f` in main: instruction limit of 1000 cycles"),
        ("main: add a 1 a\n", r"ran past the last instruction"),
    ],
)
def test_faults_name_instruction_and_address(text: str, match: str | None) -> None:
    m = Machine(assemble(text), max_cycles=1000)
    if match is None:
        m.run()
        return
    with pytest.raises(MachineError, match=match):
        m.run()


def test_write_into_the_constant_pool_is_refused() -> None:
    # Layout: peripherals, then the variable p, then the pool (whose first word is the literal below).
    first_constant = len(PERIPHERALS) + 1
    q = assemble(f"main: mov p {first_constant}\nvm 5 p\nhalt\n")
    assert q.const_lo == first_constant
    with pytest.raises(MachineError, match=r"`vm 5 p` in main: write to address \d+ in the read-only constant pool"):
        Machine(q).run()


def test_machine_configuration_errors() -> None:
    p = assemble("main: halt\n")
    with pytest.raises(ConfigError, match="max_cycles must be a positive integer"):
        Machine(p, max_cycles=0)
    m = Machine(p)
    with pytest.raises(ConfigError, match="does not fit a 32-bit word"):
        m.poke("sonar", 2**31)
    with pytest.raises(ConfigError, match="offset 1 is outside 'sonar'"):
        m.peek("sonar", 1)
    with pytest.raises(AssemblyError, match="no data word named 'radar'"):
        m.poke("radar", 1)
    with pytest.raises(AssemblyError, match="no function named 'start'"):
        m.run("start")


_OPS = ["add", "sub", "mul", "mulq", "min", "max", "and", "or", "xor", "shl", "shr", "hyp", "atan2"]


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.sampled_from(_OPS), st.integers(0, 3), st.integers(0, 3), st.integers(0, 3)),
             min_size=1, max_size=30),
    st.lists(st.integers(-(2**31), 2**31 - 1), min_size=4, max_size=4),
)  # fmt: skip
def test_compiled_and_python_loops_agree(ops: list[tuple[str, int, int, int]], values: list[int]) -> None:
    decl = "".join(f".word v{i} {v}\n" for i, v in enumerate(values))
    body = "".join(f"{op} v{a} v{b} v{c}\n" for op, a, b, c in ops)
    p = assemble(f"{decl}main:\n{body}halt\n")
    a, b = Machine(p), Machine(p)
    sa, sb = a.run(engine="numba"), b.run(engine="python")
    assert np.array_equal(a.memory, b.memory)
    assert sa == sb
    assert sa.cycles == len(ops) + 1
    assert np.all((a.memory >= -(2**31)) & (a.memory < 2**31))
