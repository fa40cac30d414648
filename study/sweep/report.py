"""The sweep's summary (one line per method), its Markdown page and its figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import methods

from .spec import MethodSpec, SweepConfig

#: below this many targets, summary.md shows the largest value beside the median, not a p95
#: (the 95th percentile of a few samples is about their maximum)
P95_MIN_TARGETS = 50


def summarize(rows: pd.DataFrame) -> pd.DataFrame:
    """One line per (arm, task, method): success rate and median / p95 / max of the counts
    and the wall time per solve (all targets, failures included), limit violations."""
    out = []
    for (arm, task, method), g in rows.groupby(["arm", "task", "method"], sort=False):
        line: dict[str, Any] = {"arm": arm, "task": task, "method": method, "targets": len(g),
                                "success_rate": float(g["success"].mean())}
        for c in ("joint_updates", "jacobian_updates", "observations", "wall_time_s"):
            line[f"{c}_median"] = float(np.median(g[c]))
            line[f"{c}_p95"] = float(np.percentile(g[c], 95))
            line[f"{c}_max"] = float(np.max(g[c]))
        # error rows have no limit check (NA): they count under errors only
        line["limit_violations"] = int(g["within_limits"].eq(False).fillna(False).sum())
        line["errors"] = int((g["status"] == "error").sum())
        line["mean_attempts"] = float(g["attempts"].mean())
        out.append(line)
    return pd.DataFrame(out)


def why_none(label: str, rows: pd.DataFrame, cfg: SweepConfig, params: dict[str, Any]) -> str:
    """Why a method solved no target, read from its rows: how its attempts ended and, when
    they ran out of updates, its budget; for a step scaled by ``h`` (a linearised update
    closes about h of the remaining error), the share 1 - (1 - h)^max_iter that
    ``max_iter`` updates can close."""
    g = rows[rows["method"] == label]
    ends = g["status"].value_counts()
    text = (f"`{label}` solved none of its {len(g)} targets; the last attempt ended "
            + ", ".join(f"`{s}` on {n}" for s, n in ends.items()))
    if ends.index[0] == "max_iter":
        text += (f": each target's {cfg.restarts + 1} attempt(s) of at most {cfg.max_iter} "
                 "joint updates ran out")
        h = params.get("h")
        if isinstance(h, (int, float)) and 0 < h < 1:
            text += (f"; its step is scaled by h = {h:g}, which closes about h of the remaining "
                     f"error per update, so {cfg.max_iter} updates leave at least "
                     f"(1 - h)^{cfg.max_iter} = {(1 - h) ** cfg.max_iter:.3g} of the starting "
                     f"error, against a tolerance of {cfg.tol:g} m (a larger h, e.g. `:h=1`, "
                     "or a larger --max-iter)")
        elif isinstance(params.get("h_min"), (int, float)):
            text += (f"; its step starts at h_min = {params['h_min']:g} of the remaining error "
                     "and grows only while the path stays on its orbit")
    elif "error" in ends.index:
        msg = g[g["status"] == "error"]["message"].iloc[0]
        text += f"; the first error: {msg}"
    return text + "."


def summary_markdown(summary: pd.DataFrame, cfg: SweepConfig, targets: int,
                     specs: list[MethodSpec], skipped: dict[str, str],
                     rows: pd.DataFrame | None = None) -> str:
    spread = "p95" if targets >= P95_MIN_TARGETS else "max"
    lines = [
        f"# Sweep: {cfg.arm}, {cfg.task} targets",
        "",
        f"{targets} targets (FK of configurations drawn uniformly within the joint limits), "
        f"seed {cfg.seed}, {cfg.system} system; up to {cfg.restarts} random restart(s) of "
        f"at most {cfg.max_iter} joint updates each.  Success: independent FK error < "
        f"{cfg.tol:g} m" + (f" and orientation error < {cfg.rot_tol:g} rad" if cfg.task == "pose"
                           else "") + " with q within the joint limits.  Counts and times are "
        "per target, summed over attempts, failures included."
        + ("" if spread == "p95" else f"  With {targets} targets a 95th percentile says little, "
           "so the largest value stands beside the median."),
        "",
        f"| method | success | joint updates median / {spread} | Jacobian updates median / "
        f"{spread} | observations median / {spread} | time per solve median / {spread} [ms] "
        "| limit violations |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for _, s in summary.iterrows():
        lines.append(
            f"| {s['method']} | {100 * s['success_rate']:.1f} % "
            f"| {s['joint_updates_median']:g} / {s[f'joint_updates_{spread}']:g} "
            f"| {s['jacobian_updates_median']:g} / {s[f'jacobian_updates_{spread}']:g} "
            f"| {s['observations_median']:g} / {s[f'observations_{spread}']:g} "
            f"| {1e3 * s['wall_time_s_median']:.3g} / {1e3 * s[f'wall_time_s_{spread}']:.3g} "
            f"| {s['limit_violations']} |"
        )
    params = {s.label: methods.get(s.name, **dict(s.params)).params() for s in specs}
    lines += ["", "Parameters: " + "; ".join(f"`{k}` = {v}" for k, v in params.items())]
    none = [m for m, r in zip(summary["method"], summary["success_rate"]) if r == 0]
    if rows is not None and none:
        lines += ["", "Why 0 %:", ""] + [f"- {why_none(m, rows, cfg, params.get(m, {}))}"
                                         for m in none]
    if skipped:
        lines += ["", "Not run:", ""] + [f"- `{k}`: {v}" for k, v in skipped.items()]
    lines += ["", "Figures: `success_vs_budget.png`, `wall_time.png`.", ""]
    return "\n".join(lines)


#: below this many targets per method the time figure shows every sample (a strip plot)
#: instead of a box plot: percentiles of a handful of samples say little
STRIP_BELOW = 50


def plot(rows: pd.DataFrame, cfg: SweepConfig, out: Path) -> None:
    """``success_vs_budget.png`` (targets solved [%] against the iteration budget) and
    ``wall_time.png`` (time per solve [ms], one horizontal row per method: every sample when
    there are fewer than ``STRIP_BELOW`` targets, else a box of the quartiles with whiskers
    at 5 and 95 %).  Colours and markers from :func:`study.style.style`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from study.style import style

    labels = list(dict.fromkeys(rows["method"]))
    budget_max = max(cfg.max_iter * (cfg.restarts + 1), 2)
    budgets = np.unique(np.geomspace(1, budget_max, 200).astype(int))
    fig, ax = plt.subplots(figsize=(6.8, 4.4))
    for m in labels:
        g = rows[rows["method"] == m]
        ju = g["joint_updates"].to_numpy()[g["success"].to_numpy()]
        st = style(m)
        ax.plot(budgets, [100.0 * np.sum(ju <= b) / len(g) for b in budgets], label=m,
                color=st["color"], ls=st["linestyle"], marker=st["marker"], markevery=20, ms=4)
    ax.set_xscale("log")
    ax.set_xlabel("iteration budget [joint updates, summed over restarts]")
    ax.set_ylabel("targets solved [%]")
    ax.set_ylim(0, 102)
    ax.set_title(f"{cfg.arm}, {cfg.task}: success against iteration budget", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "success_vs_budget.png", dpi=120, metadata={"Software": None})
    plt.close(fig)

    n = int(rows.groupby("method").size().max()) if len(rows) else 0
    fig, ax = plt.subplots(figsize=(7.2, 0.5 * len(labels) + 1.6))
    ys = np.arange(len(labels))[::-1]   # first method on top
    rng = np.random.default_rng(0)      # jitter only: the same picture every run
    for y, m in zip(ys, labels):
        t = 1e3 * np.maximum(rows.loc[rows["method"] == m, "wall_time_s"].to_numpy(), 1e-9)
        st = style(m)
        if n < STRIP_BELOW:
            ax.scatter(t, y + rng.uniform(-0.18, 0.18, len(t)), s=14, color=st["color"],
                       marker=st["marker"], alpha=0.8, label=m)
            ax.plot([np.median(t)] * 2, [y - 0.32, y + 0.32], color="k", lw=1.6)
        else:
            box = ax.boxplot([t], positions=[y], vert=False, whis=(5, 95), widths=0.6,
                             patch_artist=True, boxprops={"facecolor": st["color"], "alpha": 0.5},
                             medianprops={"color": "k"}, flierprops={"markersize": 3})
            box["boxes"][0].set_label(m)
    ax.set_yticks(ys, labels, fontsize=8)
    ax.set_ylabel("method")
    ax.set_ylim(-0.6, len(labels) - 0.4)
    ax.set_xscale("log")
    ax.set_xlabel("wall time per solve [ms] (log), summed over restarts")
    how = (f"all {n} targets, bar = median" if n < STRIP_BELOW
           else "box: quartiles, whiskers 5-95 %")
    ax.set_title(f"{cfg.arm}, {cfg.task}: time per solve ({how})", fontsize=9)
    ax.grid(True, axis="x", which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "wall_time.png", dpi=120, metadata={"Software": None})
    plt.close(fig)
