"""Markdown pipe tables, written without padding: the form of every table in ``results/``; and the footnotes that
say why a cell is :data:`MISSING`."""

from __future__ import annotations

import html
import re
from collections.abc import Iterable, Mapping, Sequence

MISSING = "–"  # a cell with no value (its table's footnotes say why)
_MARKUP = re.compile(r"([\\`*_|])")  # characters markdown would read as markup in a footnote


def _line(cells: Sequence[object]) -> str:
    return "|" + "|".join(f" {cell} " if str(cell) else " " for cell in cells) + "|"


def pipe_table(header: Sequence[object], rows: Iterable[Sequence[object]]) -> list[str]:
    """The lines of a markdown table: the header, the ``|---|`` rule and one line per row (cells as ``str``; an
    empty cell is written ``| |``).

    Raises:
        ValueError: If a row has another number of cells than the header.
    """
    lines = [_line(header), "|" + "---|" * len(header)]
    for row in rows:
        if len(row) != len(header):
            raise ValueError(f"a table row has {len(row)} cells; expected {len(header)} (the header's)")
        lines.append(_line(row))
    return lines


def markdown_text(text: str) -> str:
    """``text`` as literal markdown: markup characters (backslash, backtick, ``*``, ``_``, ``|``) backslash-escaped
    and ``&``, ``<``, ``>`` as HTML entities, so that a page rendered to HTML shows it as written."""
    return html.escape(_MARKUP.sub(r"\\\1", text), quote=False)


def footnotes(missing: Mapping[str, Sequence[str]]) -> list[str]:
    """The lines under a table that explain its :data:`MISSING` cells: for each reason, the cells it covers
    (``{reason: ["row in column", ...]}``), one paragraph each, ``"– row in column; ...: reason."``; the first line is
    blank (a line right under a table would be read as one of its rows). No missing cell: no lines."""
    lines = []
    for reason, cells in missing.items():
        lines += ["", markdown_text(f"{MISSING} {'; '.join(cells)}: {reason}.")]
    return lines
