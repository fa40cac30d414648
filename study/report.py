"""Writing tables (CSV + Markdown) and the index page of reports/."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd


def _fmt(v: Any) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return str(v)
        a = abs(v)
        if a != 0 and (a < 1e-3 or a >= 1e5):
            return f"{v:.3e}"
        return f"{v:.4g}"
    return str(v)


def markdown_table(df: pd.DataFrame) -> str:
    """A GitHub-flavoured Markdown table of ``df`` (no extra dependency)."""
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join(" --- " for _ in cols) + "|"]
    for _, row in df.iterrows():
        lines.append("| " + " | ".join(_fmt(row[c]).replace("|", "/") for c in cols) + " |")
    return "\n".join(lines) + "\n"


def write_table(df: pd.DataFrame, out: Path, stem: str, title: str = "", note: str = "") -> str:
    """Write ``stem.csv`` and ``stem.md``; returns the Markdown table."""
    df.to_csv(out / f"{stem}.csv", index=False, float_format="%.10g")
    md = markdown_table(df)
    text = (f"# {title}\n\n" if title else "") + (note + "\n\n" if note else "") + md
    (out / f"{stem}.md").write_text(text)
    return md
