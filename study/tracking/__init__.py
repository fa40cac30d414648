"""The tracking section: differential IK in a control loop (``python -m study.tracking``).

:func:`render` returns the section's Markdown for index.md, read only from the committed
files of its folder (None when the folder or its tables are absent); its verdicts are those
of ``goals.csv``, computed from ``tracking.csv`` by the run.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd


def _fmt(v: object) -> str:
    if isinstance(v, float):
        return "n/a" if v != v else f"{v:.3g}"
    return str(v)


def render(folder: Path) -> str | None:
    folder = Path(folder)
    tab, gl = folder / "tracking.csv", folder / "goals.csv"
    if not (tab.is_file() and gl.is_file()):
        return None
    df, goals = pd.read_csv(tab), pd.read_csv(gl)
    rel = folder.name
    lines = ["## Following a path at 1 kHz", "",
             "Differential IK in a control loop (`methods.track`): every tick a desired position "
             "(or pose) goes in and a joint step within the velocity, acceleration and position "
             "limits comes out.  Per arm, path, formulation and system: "
             f"[the runs]({rel}/tracking.md) (errors, limit violations, time per tick, "
             f"smoothness, counts); [goals]({rel}/goals.md).", ""]
    lines += ["| goal | measured | bound | pink | verdict |", "|---|---|---|---|---|"]
    for _, g in goals.iterrows():
        verdict = "pass" if str(g["pass"]).lower() == "true" else "FAIL"
        lines.append(f"| {g['goal']} | {_fmt(g['measured'])} | {_fmt(g['bound'])} | "
                     f"{_fmt(g['pink'])} | {verdict} |")
    known = df[df.system == "known"]
    if len(known):
        cols = ["viol_position", "viol_velocity", "viol_acceleration"]
        viol = known.groupby("method")[cols].sum().sum(axis=1).astype(int)
        worst = known.groupby("method").max_mm.max()
        where = known.loc[known.groupby("method").max_mm.idxmax(), ["method", "arm", "path"]]
        at = {r.method: f"{r.arm} {r.path}" for r in where.itertuples()}
        lines += ["", "Limit violations over every known-system run, per formulation: "
                  + ", ".join(f"{m} {v}" for m, v in viol.items()) + ".  Worst max error per "
                  "formulation [mm]: " + ", ".join(f"{m} {v:.3g} ({at[m]})" for m, v in worst.items())
                  + "."]
    for fig, what in (("paths_3d.png", "desired and followed paths"), ("error_known.png", "error over time"),
                      ("closed_loop.png", "closed loop on the plant")):
        if (folder / fig).is_file():
            lines += ["", f"![{what}]({rel}/{fig})"]
    return "\n".join(lines) + "\n"
