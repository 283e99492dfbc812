"""The report as one list of blocks (headings, paragraphs, tables, images, preformatted text), written as
markdown and as HTML, so that ``report.md`` and ``report.html`` always say the same."""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["Document"]


@dataclass(frozen=True)
class _Block:
    kind: str  # h1 … h4, p, table, img, pre
    text: str = ""
    rows: tuple[tuple[str, ...], ...] = ()


_STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;line-height:1.45}"
    "table{border-collapse:collapse;margin:1em 0;font-size:90%}td,th{border:1px solid #bbb;padding:3px 7px;"
    "text-align:right}th{background:#eee}td:first-child,th:first-child{text-align:left}"
    "img{max-width:100%;border:1px solid #ddd}pre{background:#f6f6f6;padding:1em;overflow:auto}"
)


class Document:
    """Blocks in reading order; :meth:`markdown` and :meth:`html` render them."""

    def __init__(self) -> None:
        self.blocks: list[_Block] = []

    def h(self, level: int, text: str) -> None:
        self.blocks.append(_Block(f"h{level}", text))

    def p(self, text: str) -> None:
        self.blocks.append(_Block("p", text))

    def pre(self, text: str) -> None:
        self.blocks.append(_Block("pre", text))

    def table(self, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
        self.blocks.append(_Block("table", rows=(tuple(header), *(tuple(r) for r in rows))))

    def img(self, path: str, alt: str) -> None:
        self.blocks.append(_Block("img", alt, ((path,),)))

    def extend(self, other: Document) -> None:
        """Append ``other``'s blocks (a section written apart)."""
        self.blocks.extend(other.blocks)

    def markdown(self) -> str:
        out = []
        for b in self.blocks:
            if b.kind.startswith("h"):
                out.append("#" * int(b.kind[1]) + " " + b.text)
            elif b.kind == "p":
                out.append(b.text)
            elif b.kind == "pre":
                out.append("```\n" + b.text.rstrip() + "\n```")
            elif b.kind == "img":
                out.append(f"![{b.text}]({b.rows[0][0]})")
            else:
                head, *body = (tuple(c.replace("|", "\\|") for c in row) for row in b.rows)
                lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
                lines += ["| " + " | ".join(r) + " |" for r in body]
                out.append("\n".join(lines))
        return "\n\n".join(out) + "\n"

    def html(self, title: str) -> str:
        e = html.escape
        out = [
            "<!DOCTYPE html>",
            '<html lang="en"><head><meta charset="utf-8">',
            f"<title>{e(title)}</title>",
            f"<style>{_STYLE}</style>",
            "</head><body>",
        ]
        for b in self.blocks:
            if b.kind.startswith("h"):
                out.append(f"<{b.kind}>{e(b.text)}</{b.kind}>")
            elif b.kind == "p":
                out.append(f"<p>{e(b.text)}</p>")
            elif b.kind == "pre":
                out.append(f"<pre>{e(b.text)}</pre>")
            elif b.kind == "img":
                out.append(f'<p><img src="{e(b.rows[0][0])}" alt="{e(b.text)}"></p>')
            else:
                head, *body = b.rows
                out.append("<table><thead><tr>" + "".join(f"<th>{e(c)}</th>" for c in head) + "</tr></thead><tbody>")
                out += ["<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in body]
                out.append("</tbody></table>")
        out.append("</body></html>")
        return "\n".join(out) + "\n"
