"""Writing tables (CSV + Markdown), and the manifest of what a study run wrote."""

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


def write_table(df: pd.DataFrame, out: Path, stem: str, title: str = "",
                note: str = "") -> list[Path]:
    """Write ``stem.csv`` and ``stem.md``; returns their paths."""
    paths = [out / f"{stem}.csv", out / f"{stem}.md"]
    df.to_csv(paths[0], index=False, float_format="%.10g")
    text = (f"# {title}\n\n" if title else "") + (note + "\n\n" if note else "")
    paths[1].write_text(text + markdown_table(df))
    return paths


MANIFEST = "MANIFEST.txt"


def remove_previous_outputs(out: Path) -> None:
    """Delete the files a previous run listed in ``out/MANIFEST.txt`` (and nothing else), so
    that a run never leaves stale tables or figures beside fresh ones."""
    manifest = out / MANIFEST
    if not manifest.is_file():
        return
    root = out.resolve()
    for line in manifest.read_text().splitlines():
        path = (out / line.strip()).resolve()
        if line.strip() and root in path.parents and path.is_file():
            path.unlink()
    manifest.unlink()


def write_manifest(out: Path, written: list[Path]) -> Path:
    """List every file this run wrote, relative to ``out``."""
    rel = sorted({str(p.relative_to(out)) for p in written})
    path = out / MANIFEST
    path.write_text("\n".join(rel) + "\n")
    return path
