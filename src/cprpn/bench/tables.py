"""Formatting of bench numbers into Markdown and CSV tables (one home for the cell rules)."""
from __future__ import annotations

import csv
import io

import numpy as np


def _f(v, digits: int = 2, dash: str = "–") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return dash
    if isinstance(v, float):
        return f"{v:,.{digits}f}"
    return str(v)


def _t(v) -> str:
    """Seconds with 3 significant digits."""
    if v is None:
        return "–"
    return f"{v:.3g}"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def csv_text(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()
