"""The section's tables and figure, computed from the rows of :mod:`study.redundancy.run`.

- ``summary``: per (arm, task, objective, method): scenarios, task success, the median of the
  objective's measure over the scenarios both this run and the baseline solved, its ratio to the
  baseline's median there (the ``lm`` minimum-norm choice), the largest final task error among
  the successes over tol (the priority check: <= 1), the successes lost against the same method
  without a secondary term, limit violations, median joint updates and time per solve.
- ``goal``: the issue's goal, checked per objective on the evaluation split (module
  :func:`goal_table`).
- ``improvement.png``: the secondary ratio to ``lm`` against the joint updates per solve.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .run import NONE

#: the measure of each objective, and whether larger is better
MEASURE = {"posture": ("posture_rad", False), "limits": ("margin_path", True),
           "manipulability": ("manipulability", True)}
REAL = ("panda", "xarm7", "ur5", "kinova")
#: the lexicographic formulations (the task never traded): the "no loss" goal is theirs
HIERARCHICAL = ("nullspace", "task-priority", "hqp", "sns", "nlp-secondary", "kernel-nullspace")
WEIGHTED = ("qp-posture", "qp-posture-casadi")


def _paired(df: pd.DataFrame, base: pd.DataFrame, col: str) -> tuple[float, float, int]:
    """(median of col, median of the baseline's col, count) over scenarios both solved."""
    a = df[df.success].set_index("scenario")[col]
    b = base[base.success].set_index("scenario")[col]
    idx = a.index.intersection(b.index)
    if not len(idx):
        return float("nan"), float("nan"), 0
    return float(np.median(a[idx])), float(np.median(b[idx])), len(idx)


def summary_table(runs: pd.DataFrame, baseline: str = "lm") -> pd.DataFrame:
    rows = []
    for (arm, task), g in runs.groupby(["arm", "task"], sort=False):
        base = g[(g.method == baseline) & (g.objective == NONE)]
        for (method, objective), r in g.groupby(["method", "objective"], sort=False):
            plain = g[(g.method == method) & (g.objective == NONE)].set_index("scenario").success
            mine = r.set_index("scenario").success
            lost = int((plain.reindex(mine.index, fill_value=False) & ~mine).sum())
            row = {"arm": arm, "task": task, "objective": objective, "method": method,
                   "scenarios": len(r), "success": float(r.success.mean())}
            if objective in MEASURE:
                col, _ = MEASURE[objective]
                med, bmed, k = _paired(r, base, col)
                row.update(measure=col, median=med, baseline_median=bmed, paired=k,
                           ratio=med / bmed if bmed and np.isfinite(bmed) and bmed != 0 else float("nan"))
                if objective == "limits":
                    fmed, fbmed, _ = _paired(r, base, "margin_final")
                    row["final_margin_ratio"] = fmed / fbmed if fbmed else float("nan")
            ok = r[r.success]
            row.update(max_error_over_tol=float((ok.error_m / ok.tol_m).max()) if len(ok) else float("nan"),
                       lost_vs_plain=lost, violations=int(r.violations.sum()),
                       median_updates=float(r.joint_updates.median()),
                       median_ms=float(r.wall_s.median() * 1e3))
            rows.append(row)
    return pd.DataFrame(rows)


def goal_table(summary: pd.DataFrame, cfg: dict[str, Any]) -> pd.DataFrame:
    """Per objective: the formulation that meets the goal on every real arm's position suite
    (success >= max(success_min... see below), median ratio past the threshold) with the best
    worst-arm ratio; then the hierarchical no-loss check and the peer comparison.

    Success bar per arm and task: min(success_min, the best success of any method without a
    secondary term there) -- "at least the best method without a secondary term, >= 99 %" read
    as: no worse than the best plain method, and 99 % where that reaches it."""
    g = cfg["goal"]
    bars = [("posture", "posture", "ratio", "<=", g["posture_ratio_max"], "posture_rad"),
            ("limits", "limits", "ratio", ">=", g["margin_ratio_min"], "margin_path"),
            ("limits (final q)", "limits", "final_margin_ratio", ">=", g["margin_ratio_min"],
             "margin_final"),
            ("manipulability", "manipulability", "ratio", ">=", g["manipulability_ratio_min"],
             "manipulability")]
    forms = list(cfg["formulations"])
    real = summary[summary.arm.isin(REAL) & (summary.task == "position")]
    rows = []
    for label, objective, col, op, bar, measure in bars:
        best = None
        for m in forms:
            r = real[(real.method == m) & (real.objective == objective)]
            if r.empty:
                continue
            ok_arms, worst = [], None
            for arm, ra in r.groupby("arm"):
                plain = real[(real.arm == arm) & (real.objective == NONE)].success.max()
                need = min(float(g["success_min"]), float(plain))
                ratio = float(ra[col].iloc[0])
                good = ra.success.iloc[0] >= need and (ratio <= bar if op == "<=" else ratio >= bar)
                ok_arms.append(bool(good))
                worst = ratio if worst is None else (max(worst, ratio) if op == "<=" else min(worst, ratio))
            cand = (all(ok_arms) and len(ok_arms) == len(REAL), -worst if op == ">=" else worst, m,
                    worst, float(r.success.min()))
            if best is None or (cand[0], -cand[1]) > (best[0], -best[1]):
                best = cand
        if best is None:
            continue
        met, _, m, worst, smin = best
        rows.append({"goal": f"{label}: median {measure} ratio {op} {bar:g} on every "
                             f"real arm (position), success >= min({g['success_min']:g}, best plain)",
                     "formulation": m, "value": f"worst-arm ratio {worst:.3g}, lowest success {smin:.3g}",
                     "met": "yes" if met else "no"})
    hier = summary[summary.method.isin(HIERARCHICAL) & (summary.objective != NONE)]
    lost = int(hier.lost_vs_plain.sum())
    worst_err = float(hier.max_error_over_tol.max())
    rows.append({"goal": "hierarchical (" + ", ".join(HIERARCHICAL) + "): no success lost against "
                         "the same method without a secondary term, final task error within tol",
                 "formulation": ", ".join(HIERARCHICAL),
                 "value": f"{lost} lost, largest error/tol {worst_err:.3g}",
                 "met": "yes" if lost == 0 and worst_err <= 1 else "no"})
    for name in WEIGHTED:
        weighted = summary[(summary.method == name) & (summary.objective != NONE)]
        if weighted.empty:
            continue
        rows.append({"goal": f"weighted ({name}): what it trades (successes lost, largest error/tol)",
                     "formulation": name,
                     "value": f"{int(weighted.lost_vs_plain.sum())} lost, largest error/tol "
                              f"{float(weighted.max_error_over_tol.max()):.3g}", "met": "reported"})
    viol = int(summary.violations.sum())
    rows.append({"goal": "limit violations along every path (limits enforced)", "formulation": "all",
                 "value": str(viol), "met": "yes" if viol == 0 else "no"})
    peer = cfg.get("peer")
    if peer:
        p = summary[(summary.method == peer) & (summary.objective == "posture")]
        cands = summary[summary.method.isin(forms) & (summary.objective == "posture")]
        best_m, best_key = None, None
        for m, r in cands.groupby("method"):
            j = r.merge(p, on=["arm", "task"], suffixes=("", "_peer"))
            if j.empty:
                continue
            as_good = (j.success >= j.success_peer).all() and (j["median"] <= j.median_peer * 1.0001).all()
            key = (bool(as_good),
                   float((j.median_ms_peer / j.median_ms).min()))
            if best_key is None or key > best_key:
                best_m, best_key = m, key
        if best_m is not None:
            speed = best_key[1]
            rows.append({"goal": f"best formulation vs {peer} (posture, every suite): success and median "
                                 f"posture distance at least as good, >= {g['peer_speedup_min']:g}x faster "
                                 "per solve",
                         "formulation": best_m,
                         "value": f"as good on every suite: {'yes' if best_key[0] else 'no'}; slowest "
                                  f"speed-up {speed:.3g}x",
                         "met": "yes" if best_key[0] and speed >= g["peer_speedup_min"] else "no"})
    return pd.DataFrame(rows)


def improvement_figure(summary: pd.DataFrame, path: Path) -> Path:
    """Median secondary ratio to lm against median joint updates per solve, real arms, position."""
    import matplotlib.pyplot as plt

    real = summary[summary.arm.isin(REAL) & (summary.task == "position") & summary.objective.isin(MEASURE)]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for ax, objective in zip(axes, MEASURE):
        r = real[real.objective == objective]
        for m, rm in r.groupby("method"):
            ax.scatter(rm.median_updates, rm.ratio, label=m, s=25)
        ax.axhline(1.0, color="grey", lw=0.8, ls="--", label="lm (ratio 1)")
        ax.set_xlabel("joint updates per solve (median, per arm)")
        ax.set_ylabel(f"{MEASURE[objective][0]} / lm's (median)")
        ax.set_title(objective)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
