"""Cells of the study's Markdown tables: escaped text and numbers to three digits."""

from __future__ import annotations

import math


def md_cell(text: str, limit: int = 160) -> str:
    """``text`` as one Markdown table cell: ``|`` escaped, one line, cut at a word boundary."""
    one = " ".join(str(text).split())
    if len(one) > limit:
        cut = one[:limit].rsplit(" ", 1)[0].rstrip(",;:")
        one = cut + " …"
    return one.replace("|", "\\|")


def fmt_number(x: float | None, nd: int = 3) -> str:
    """``x`` to ``nd`` significant digits; ``—`` for a missing or non-finite value."""
    return "—" if x is None or not math.isfinite(x) else f"{x:.{nd}g}"
