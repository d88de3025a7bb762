"""What the experiments' report writers share: numbers as table text, markdown table
heads and rows, and publishing a page atomically (:func:`pystanfldcrf.atomic.write_text`,
its folder made if needed). Figures: :mod:`pystanfldcrf.evaluation.plots` (written
atomically too)."""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from pystanfldcrf import atomic


def fmt(value: Any, digits: int = 1, *, missing: str = "-", unit: str = "",
        negative_zero: bool = True) -> str:
    """``value`` with ``digits`` decimals and ``unit``; ``missing`` for None, NaN and
    infinities. ``negative_zero=False`` prints a value that rounds to -0 as 0."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return missing
    if not negative_zero:
        value = round(value, digits) + 0.0
    return f"{value:.{digits}f}{unit}"


def table_head(columns: Sequence[str]) -> list[str]:
    """The header line and the rule line of a markdown table with ``columns``."""
    return ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def table_row(cells: Iterable[Any]) -> str:
    """One markdown table row (cells as given, str() of each)."""
    return "| " + " | ".join(str(c) for c in cells) + " |"


def table(columns: Sequence[str], rows: Iterable[Iterable[Any]]) -> list[str]:
    """A whole markdown table: :func:`table_head` and one :func:`table_row` per row."""
    return table_head(columns) + [table_row(r) for r in rows]


def publish(path: str | os.PathLike[str], lines: Sequence[str] | str) -> Path:
    """Write a page (its lines joined by newlines, or the text) to ``path`` atomically,
    making its folder if needed."""
    text = lines if isinstance(lines, str) else "\n".join(lines)
    return atomic.write_text(path, text, make_parents=True)
