"""The instruction set of the emulated 32-bit integer-only CPU (thesis 3.5.1, Tables 11/12; SPEC §7).

The machine has separate instruction and data memories; every variable and every peripheral is one 32-bit
data word; there is no floating point and no register besides the instruction pointer and the data pointer
used by the two memory-addressing instructions. Every instruction takes **one clock cycle** (the thesis's
assumption). Syntax: the mnemonic, then operands separated by one space, destination last
(``add a b c`` is ``c = a + b``).

The thesis's three types, and how we completed them (its Annex B/C, the full list, is lost; the additions are
**project choices**):

* **A, conditional function calls**: ``call f``, ``ret``, ``if<cc> a b f`` (call f when ``a <cc> b``),
  ``if<cc>2 a b f g`` (call f, else g: Figure 27's ``ifge2``), ``if<cc>r a b`` (return when ``a <cc> b``),
  ``w<cc> a b f`` (while ``a <cc> b`` call f: f returns to the ``w`` instruction, which tests again; Figure
  28's ``wg``). ``cc`` is one of ``e ne g ge l le`` (``== != > >= < <=``) or ``t`` with a single operand
  (``a != 0``: the thesis's "the value of a certain variable is true"). There are no jumps: every label is
  a function. ``halt`` stops the machine (ours); a ``ret`` with no caller also stops it.
  The thesis's Table 12 prints ``iflr v0 v1`` beside ``if(v0<=v1) return``; with the systematic names of
  SPEC §7 ``iflr`` is ``<`` and ``<=`` is ``iflerr``: we keep the systematic names.
* ``mov`` is the one instruction written **destination first**: ``mov r 1`` is ``r = 1``. The thesis's
  Figures 28, 29 and 32 use it so (``mov r 1``, ``mov i 0``, ``mov i first``) as does the 80C51's ``MOV``
  the set was modelled on; its Table 12 prints ``mov v0 v1`` as ``v1=v0``, which would make those programs
  write into literals. We follow the figures, whose results are known.
* **B, arithmetic** on 32-bit two's-complement words, results wrapped to 32 bits unless marked
  *saturating*. The fixed-point and trigonometric instructions work on **Q16.16** words (value x is stored
  as round(x * 65536); angles in radians), as a CORDIC unit or a table would; results are rounded to
  nearest (ties towards +infinity) and saturate to the 32-bit range.
* **C, memory addressing**: ``ma v p`` (p = address of v), ``mv p v`` (v = word at address p); and ours,
  ``vm v p`` (word at address p = v), without which arrays could be read but never written.

Return addresses live in a small hardware return stack (as PIC microcontrollers have): it is not data memory,
programs cannot address it, and its depth (:data:`CALL_DEPTH`) bounds the nesting of calls.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "CALL_DEPTH",
    "CONDITIONS",
    "INSTRUCTIONS",
    "Instruction",
    "by_mnemonic",
    "reference_markdown",
]

#: Depth of the hardware return stack.
CALL_DEPTH = 64

#: Condition codes: name -> (code, C operator). ``t`` takes one operand and means ``a != 0``.
CONDITIONS: dict[str, tuple[int, str]] = {
    "e": (0, "=="),
    "ne": (1, "!="),
    "g": (2, ">"),
    "ge": (3, ">="),
    "l": (4, "<"),
    "le": (5, "<="),
    "t": (6, "!= 0"),
}

# Opcodes (the numbers the interpreter dispatches on).
HALT, CALL, RET, IF, IF2, IFR, WHILE = 0, 1, 2, 3, 4, 5, 6
MOV, ADD, SUB, MUL, DIV, REM, NEG, ABS, MIN, MAX = 10, 11, 12, 13, 14, 15, 16, 17, 18, 19
AND, OR, XOR, SHL, SHR = 20, 21, 22, 23, 24
MULQ, DIVQ, SQRT, SQRTQ, HYP, SIN, COS, TAN, ATAN, ATAN2 = 30, 31, 32, 33, 34, 35, 36, 37, 38, 39
MA, MV, VM = 40, 41, 42

#: Operand kinds: ``r`` a word read (variable, array, peripheral or literal), ``w`` a word written (not a
#: literal), ``n`` a named word whose address is taken, ``f`` a function label.
OPERAND_KINDS = ("r", "w", "n", "f")


@dataclass(frozen=True)
class Instruction:
    """One mnemonic of the instruction set.

    Attributes:
        mnemonic: as written in assembly.
        opcode: the interpreter's code.
        cc: condition code for the conditional family, -1 otherwise.
        operands: one kind letter per operand (see :data:`OPERAND_KINDS`).
        kind: the thesis's type: ``A`` conditional call, ``B`` arithmetic, ``C`` memory addressing.
        effect: the effect in C.
        cycles: clock cycles (always 1: the thesis's assumption).
        origin: ``thesis`` (named in Tables 11/12 or Figures 26-32) or ``project`` (our completion).
    """

    mnemonic: str
    opcode: int
    cc: int
    operands: str
    kind: str
    effect: str
    origin: str
    cycles: int = 1

    @property
    def syntax(self) -> str:
        """The instruction as written: reads are ``a``, ``b``; the write ``c``; an address taken ``v``;
        functions ``f``, ``g`` (the letters of :attr:`effect`)."""
        letters = {"r": iter("ab"), "w": iter("c"), "n": iter("v"), "f": iter("fg")}
        return " ".join([self.mnemonic, *(next(letters[k]) for k in self.operands)])


def _conditionals() -> list[Instruction]:
    out: list[Instruction] = []
    thesis = {"ifge", "ifge2", "wg", "wl", "wge", "iflr"}
    for cc, (code, op) in CONDITIONS.items():
        one = cc == "t"
        test = f"a {op}" if one else f"a {op} b"
        ops = "r" if one else "rr"
        rows = [
            (f"if{cc}", IF, ops + "f", f"if ({test}) f();"),
            (f"if{cc}2", IF2, ops + "ff", f"if ({test}) f(); else g();"),
            (f"if{cc}r", IFR, ops, f"if ({test}) return;"),
            (f"w{cc}", WHILE, ops + "f", f"while ({test}) f();"),
        ]
        for mnemonic, opcode, operands, effect in rows:
            origin = "thesis" if mnemonic in thesis else "project"
            out.append(Instruction(mnemonic, opcode, code, operands, "A", effect, origin))
    return out


_Q = "Q16.16, rounded to nearest, saturating"
INSTRUCTIONS: tuple[Instruction, ...] = (
    Instruction("call", CALL, -1, "f", "A", "f();", "thesis"),
    Instruction("ret", RET, -1, "", "A", "return; (with no caller: stop)", "thesis"),
    Instruction("halt", HALT, -1, "", "A", "stop the machine", "project"),
    *_conditionals(),
    Instruction("mov", MOV, -1, "wr", "B", "c = a; (destination FIRST, as the thesis's figures and 80C51)", "thesis"),
    Instruction("add", ADD, -1, "rrw", "B", "c = a + b;", "thesis"),
    Instruction("sub", SUB, -1, "rrw", "B", "c = a - b;", "thesis"),
    Instruction("mul", MUL, -1, "rrw", "B", "c = a * b; (low 32 bits)", "thesis"),
    Instruction("div", DIV, -1, "rrw", "B", "c = a / b; (truncated towards 0, as C)", "thesis"),
    Instruction("rem", REM, -1, "rrw", "B", "c = a % b; (sign of a, as C)", "thesis"),
    Instruction("neg", NEG, -1, "rw", "B", "c = -a;", "project"),
    Instruction("abs", ABS, -1, "rw", "B", "c = a < 0 ? -a : a;", "project"),
    Instruction("min", MIN, -1, "rrw", "B", "c = a < b ? a : b;", "project"),
    Instruction("max", MAX, -1, "rrw", "B", "c = a > b ? a : b;", "project"),
    Instruction("and", AND, -1, "rrw", "B", "c = a & b;", "project"),
    Instruction("or", OR, -1, "rrw", "B", "c = a | b;", "project"),
    Instruction("xor", XOR, -1, "rrw", "B", "c = a ^ b;", "project"),
    Instruction("shl", SHL, -1, "rrw", "B", "c = a << (b & 31);", "project"),
    Instruction("shr", SHR, -1, "rrw", "B", "c = a >> (b & 31); (arithmetic)", "project"),
    Instruction("mulq", MULQ, -1, "rrw", "B", f"c = a * b / 2^16; ({_Q}, 64-bit product)", "project"),
    Instruction("divq", DIVQ, -1, "rrw", "B", f"c = a * 2^16 / b; ({_Q})", "project"),
    Instruction("sqrt", SQRT, -1, "rw", "B", "c = floor(sqrt(a)); (integer; a >= 0)", "project"),
    Instruction("sqrtq", SQRTQ, -1, "rw", "B", f"c = sqrt(a); ({_Q}; a >= 0)", "project"),
    Instruction("hyp", HYP, -1, "rrw", "B", "c = sqrt(a*a + b*b); (any scale, rounded, saturating)", "project"),
    Instruction("sin", SIN, -1, "rw", "B", f"c = sin(a); ({_Q})", "thesis"),
    Instruction("cos", COS, -1, "rw", "B", f"c = cos(a); ({_Q})", "thesis"),
    Instruction("tan", TAN, -1, "rw", "B", f"c = tan(a); ({_Q})", "thesis"),
    Instruction("atan", ATAN, -1, "rw", "B", f"c = atan(a); ({_Q})", "project"),
    Instruction("atan2", ATAN2, -1, "rrw", "B", "c = atan2(a, b); (a, b any common scale; c Q16.16)", "project"),
    Instruction("ma", MA, -1, "nw", "C", "c = &v;", "thesis"),
    Instruction("mv", MV, -1, "rw", "C", "c = *a;", "thesis"),
    Instruction("vm", VM, -1, "rr", "C", "*b = a;", "project"),
)

_BY_MNEMONIC = {ins.mnemonic: ins for ins in INSTRUCTIONS}


def by_mnemonic(mnemonic: str) -> Instruction | None:
    """The instruction called ``mnemonic``, or None."""
    return _BY_MNEMONIC.get(mnemonic)


def reference_markdown() -> str:
    """The instruction set as a Markdown table (syntax, type, effect, cycles, origin)."""
    lines = [
        "| syntax | type | effect (C) | cycles | origin |",
        "|---|---|---|---|---|",
    ]
    lines.extend(
        f"| `{ins.syntax}` | {ins.kind} | `{ins.effect}` | {ins.cycles} | {ins.origin} |" for ins in INSTRUCTIONS
    )
    return "\n".join(lines) + "\n"
