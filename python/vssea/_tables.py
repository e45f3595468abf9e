"""Tables rendered once as Markdown and once as HTML (the report and the datasheet share them)."""

from __future__ import annotations

import html
from dataclasses import dataclass, field

__all__ = ["Table"]


@dataclass(frozen=True)
class Table:
    """A titled table of already formatted cells; ``caption`` is prose shown under it."""

    title: str
    header: list[str]
    rows: list[list[str]]
    caption: str = ""
    emphasis: set[tuple[int, int]] = field(default_factory=set)
    """``(row, column)`` cells shown bold (e.g. a claim that does not hold)."""
    classes: dict[tuple[int, int], str] = field(default_factory=dict)
    """``(row, column) -> CSS class`` of cells in the HTML (the report colours its verdicts by it)."""

    def markdown(self) -> str:
        def cell(i, j, text):
            text = str(text).replace("|", "\\|").replace("\n", " ")
            return f"**{text}**" if (i, j) in self.emphasis else text

        lines = ["| " + " | ".join(cell(-1, j, h) for j, h in enumerate(self.header)) + " |"]
        lines.append("|" + "---|" * len(self.header))
        for i, row in enumerate(self.rows):
            lines.append("| " + " | ".join(cell(i, j, c) for j, c in enumerate(row)) + " |")
        if self.caption:
            lines += ["", self.caption]
        return "\n".join(lines)

    def html(self) -> str:
        def cell(i, j, text, tag="td"):
            body = html.escape(str(text))
            if (i, j) in self.emphasis:
                body = f"<strong>{body}</strong>"
            cls = self.classes.get((i, j))
            return f"<{tag} class='{html.escape(cls)}'>{body}</{tag}>" if cls else f"<{tag}>{body}</{tag}>"

        head = "".join(cell(-1, j, h, "th") for j, h in enumerate(self.header))
        body = "\n".join("<tr>" + "".join(cell(i, j, c) for j, c in enumerate(row)) + "</tr>" for i, row in enumerate(self.rows))
        cap = f"\n<p class='caption'>{html.escape(self.caption)}</p>" if self.caption else ""
        title = f"<caption>{html.escape(self.title)}</caption>" if self.title else ""
        return f"<table>{title}\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>{cap}"
