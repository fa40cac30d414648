"""The section of index.md, read only from the committed files of ``reports/redundancy``."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from study.report import markdown_table

NAME = "redundancy"
PEER = "pink-posture"


def _best_per_objective(summary: pd.DataFrame) -> list[str]:
    """For each objective, on the real arms' position suites: the formulation (the peer left
    out) with the best median over arms of its per-arm median ratio to lm, among those that lose
    no success against lm on any arm (computed, not typed)."""
    out = []
    real = summary[summary.arm.isin(["panda", "xarm7", "ur5", "kinova"]) & (summary.task == "position")
                   & (summary.method != PEER)]
    lm = real[(real.method == "lm") & (real.objective == "none")].set_index("arm").success
    for objective, larger, col, what in (
            ("posture", False, "ratio", "posture distance"),
            ("limits", True, "final_margin_ratio", "joint-limit margin at the returned q"),
            ("manipulability", True, "ratio", "final manipulability")):
        r = real[real.objective == objective].copy()
        if r.empty or col not in r:
            continue
        r["ratio"] = r[col]
        r["lm_success"] = r.arm.map(lm)
        r["keeps"] = r.success >= r.lm_success
        agg = r.groupby("method").agg(ratio=("ratio", "median"), ms=("median_ms", "median"),
                                      updates=("median_updates", "median"), keeps=("keeps", "all"))
        keep = agg[agg.keeps] if agg.keeps.any() else agg
        m = keep.ratio.idxmax() if larger else keep.ratio.idxmin()
        a = agg.loc[m]
        kept = ("no success lost against lm on any real arm" if a.keeps
                else "loses success against lm on some arm")
        out.append(f"- **{objective}** ({what}): `{m}` (median over arms of the per-arm median ratio to `lm` "
                   f"{a.ratio:.3g}, {a.updates:.0f} joint updates and {a.ms:.3g} ms per solve; {kept})")
    return out


def render(folder: Path) -> str | None:
    """The Markdown of the section (None when ``folder`` holds no run)."""
    folder = Path(folder)
    if not (folder / "summary.csv").is_file() or not (folder / "goal.csv").is_file():
        return None
    summary = pd.read_csv(folder / "summary.csv")
    goal = pd.read_csv(folder / "goal.csv")
    n = int(summary.scenarios.max()) if len(summary) else 0
    met = int((goal.met == "yes").sum())
    judged = int(goal.met.isin(["yes", "no"]).sum())
    forms = sorted(set(summary.method) - {"lm", PEER})
    lines = ["## Using the redundancy: secondary objectives", "",
             f"{len(forms)} formulations ({', '.join(f'`{m}`' for m in forms)}) resolve the free "
             f"joints for three secondary objectives (posture, "
             f"joint-limit margin, manipulability), against `lm`'s minimum-norm choice and `{PEER}` "
             f"(pink's posture task at matched weight), on {n} evaluation scenarios per arm and task "
             f"(known system). Goal: {met} of {judged} "
             f"checks met ([goal]({NAME}/goal.md), [summary]({NAME}/summary.md)).", "",
             "Which formulation resolves redundancy best, per objective (real arms, position):", ""]
    lines += _best_per_objective(summary)
    lines += ["", markdown_table(goal),
              f"![secondary improvement against joint updates]({NAME}/improvement.png)", ""]
    return "\n".join(lines)
