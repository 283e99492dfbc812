"""The instruction table and the assembler: syntax, the thesis's examples, and every documented error."""

from __future__ import annotations

import pytest

from rescuemap.embedded import isa
from rescuemap.embedded.assembler import assemble
from rescuemap.embedded.fixedpoint import to_fixed
from rescuemap.embedded.peripherals import PERIPHERALS, address_of, pose_words
from rescuemap.errors import ArrayError, AssemblyError, ConfigError


def test_every_mnemonic_is_unique_and_documented() -> None:
    names = [ins.mnemonic for ins in isa.INSTRUCTIONS]
    assert len(names) == len(set(names))
    table = isa.reference_markdown()
    for ins in isa.INSTRUCTIONS:
        assert f"`{ins.syntax}`" in table
        assert ins.cycles == 1
        assert ins.kind in "ABC"


def test_conditional_family_is_complete() -> None:
    for cc in ("e", "ne", "g", "ge", "l", "le", "t"):
        for form in (f"if{cc}", f"if{cc}2", f"if{cc}r", f"w{cc}"):
            assert isa.by_mnemonic(form) is not None, form
    # the thesis's names
    for name in ("ifge2", "wg", "wl", "wge", "call", "ret", "mov", "add", "sin", "ma", "mv", "div", "rem"):
        assert isa.by_mnemonic(name) is not None


def test_literals_constants_and_sums() -> None:
    p = assemble(".const N 3\n.space arr N+2 7\nmain: mov x 0.5q\nadd x 0x10 x\nmov y N-1\nhalt\n")
    assert p.sizes["arr"] == 5
    assert p.data[p.address("arr")] == 7
    pool = set(p.data[p.const_lo : p.const_hi].tolist())
    assert {32768, 16, 2} <= pool
    assert p.entry == p.start_of("main")


def test_defines_override_constants() -> None:
    p = assemble(".const N 3\n.space arr N\nhalt\n", defines={"N": 9})
    assert p.sizes["arr"] == 9


def test_labels_on_their_own_line_or_with_an_instruction() -> None:
    p = assemble("main:\n  call f\n  halt\nf: add a 1 a\n  ret\n")
    assert p.functions == ("main", "f")
    assert p.starts == (0, 2)
    assert p.texts[2] == "add a 1 a"


def test_variables_allocated_on_first_use_after_declared_words() -> None:
    p = assemble(".word w 5\nmain: add w q r\nhalt\n")
    n = len(PERIPHERALS)
    assert p.address("w") == n
    assert p.address("q") == n + 1
    assert p.address("r") == n + 2


def test_peripherals_have_fixed_addresses() -> None:
    assert address_of("sonar") == 0
    assert address_of("ir") == 1
    p = assemble("main: mov light_out light_in\nhalt\n")
    assert p.address("light_out") == address_of("light_out")
    with pytest.raises(ConfigError, match="unknown peripheral 'radar'"):
        address_of("radar")
    words = pose_words((1.0, 0.0, 0.0), (0.0, 0.0, 0.5), 0.25, -0.25)
    assert (words["pose_x"], words["pose_yaw"], words["tilt"]) == (65536, 32768, -16384)
    with pytest.raises(ArrayError, match=r"cannot convert NaN to a Q16.16 word \(at flat index 6\)"):
        pose_words((1.0, 0.0, 0.0), (0.0, 0.0, 0.5), float("nan"), 0.0)


def test_fixed_point_words_round_saturate_and_refuse_nan() -> None:
    assert to_fixed([1.0, -0.5, 0.75 * 2.0**-16, 1e6, -1e6]).tolist() == [65536, -32768, 1, 2**31 - 1, -(2**31)]
    with pytest.raises(ArrayError, match=r"cannot convert NaN to a Q16.16 word \(at flat index 3\)"):
        to_fixed([[0.0, 1.0], [2.0, float("nan")]])


def test_unknown_names_of_a_program() -> None:
    p = assemble("main: mov w 1\nhalt\n", source="tiny.asm")
    assert p.start_of("main") == 0
    with pytest.raises(AssemblyError, match=r"tiny\.asm: no function named 'start'"):
        p.start_of("start")
    with pytest.raises(AssemblyError, match=r"tiny\.asm: no data word named 'v'"):
        p.address("v")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("main: mov a 1\nfoo a b\n", r"<asm>:2: unknown instruction 'foo'"),
        ("main: call nowhere\n", r"<asm>:1: undefined label 'nowhere'"),
        ("main:\n\nadd a b\n", r"<asm>:3: add takes 3 operand\(s\) \(add a b c\), got 2"),
        ("main: add a b 1\n", r"<asm>:1: operand '1' of add is a literal and cannot be written"),
        ("main: ma 5 p\n", r"operand '5' of ma is a literal and cannot have its address taken"),
        ("f: ret\nf: ret\n", r"<asm>:2: label 'f' defined twice \(first on line 1\)"),
        (".strict\nmain: add a b c\n", r"<asm>:2: undeclared variable 'a' \(.strict is on\)"),
        (".bogus x\nhalt\n", r"<asm>:1: unknown directive '.bogus'"),
        (".word w\nhalt\n", r"<asm>:1: .word takes a name and at least one value"),
        (".word w 1\n.var w\nhalt\n", r"<asm>:2: data word 'w' is declared twice"),
        ("main: mov a 99999999999\n", r"literal 99999999999 does not fit a 32-bit word"),
        (".word f 1\nf: ret\n", r"<asm>:2: 'f' is both a label and a data word"),
        ("main: add f 1 a\nf: ret\n", r"<asm>:1: 'f' is a function label, not a data word"),
        ("; nothing\n", r"the program has no instructions"),
        (".space a N\nhalt\n", r"'N' is not a number or a .const"),
    ],
)
def test_assembly_errors_name_the_line(text: str, match: str) -> None:
    with pytest.raises(AssemblyError, match=match):
        assemble(text)


def test_defines_of_unknown_constants_are_refused() -> None:
    with pytest.raises(AssemblyError, match=r"defines name no \.const of the program: M"):
        assemble(".const N 1\nhalt\n", defines={"M": 2})


def test_package_readme_carries_the_current_instruction_table() -> None:
    from pathlib import Path

    readme = (Path(__file__).parents[2] / "src" / "rescuemap" / "embedded" / "README.md").read_text("utf-8")
    assert isa.reference_markdown() in readme
    for p in PERIPHERALS:
        assert f"| `{p.name}` | {p.address} |" in readme
