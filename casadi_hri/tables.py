"""Markdown pipe tables, written without padding: the form of every table in ``results/``."""

from __future__ import annotations

from collections.abc import Iterable, Sequence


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
