"""Markdown pieces of the report: numbers as text, tables, values with
their confidence intervals."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd


def fmt(v, digits=3) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}g}"
    return str(v)


def md_table(frame: pd.DataFrame, columns: list[str], headers: list[str] | None = None) -> str:
    if not len(frame):
        return "(none)\n"
    headers = headers or columns
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for _, r in frame.iterrows():
        lines.append("| " + " | ".join(fmt(r.get(c)) for c in columns) + " |")
    return "\n".join(lines) + "\n"


def value_ci(row, name) -> str:
    v = row.get(name)
    if v is None or not isinstance(v, float) or not math.isfinite(v):
        return "-"
    lo, hi = row.get(f"{name}_lo"), row.get(f"{name}_hi")
    if lo is None or not math.isfinite(lo):
        return f"{v:.3g} (fixed)"
    return f"{v:.3g} [{lo:.3g}, {hi:.3g}]"
