"""index.md's "Which formulation when": one line per situation, each read from a table of
this run and linking to it.

Situations: position targets on a known system, for speed (the real-arm sweeps) and for a
straight path (the scenario suites); the unknown system (finite differences) and the Broyden
system (secant updates) of the suites; a noisy plant with a wrong model (the robustness
section); pose targets.  A line is written only when the stage behind it ran, and says what
decides it: the fastest at the median among the methods solving the most targets; among the
methods whose success rate is at least the reference's (``newton-adaptive``), the smallest p90
path deviation or the fewest observations; on the noisy plant, the cell whose Wilson interval
supports the goal.
"""

from __future__ import annotations

from typing import Any

import pandas as pd

from study.arms import arm_table
from study.index import IndexContext

REFERENCE = "newton-adaptive"
MED = "time per solve, median [ms]"


def _col(df: pd.DataFrame, *names: str) -> str:
    """The first of ``names`` that is a column of ``df`` (a renamed column keeps working)."""
    for n in names:
        if n in df.columns:
            return n
    raise KeyError(f"none of {names} in the table's columns {list(df.columns)}")


def speed_line(ctx: IndexContext) -> str | None:
    """Position, known system, speed: the fastest method per arm among the best-solving."""
    folders = ctx.tables.get("arms")
    if not folders:
        return None
    wins: dict[str, list[tuple[str, float, float]]] = {}
    for arm, folder in folders.items():
        table, _ = arm_table(folder)
        top = table[table["success [%]"] == table["success [%]"].max()].sort_values(MED)
        first = top.iloc[0]
        second = float(top[MED].iloc[1]) if len(top) > 1 else float("nan")
        wins.setdefault(str(first.method), []).append((arm, float(first[MED]), second))
    best, arms = max(wins.items(), key=lambda kv: len(kv[1]))
    ratio = ", ".join(f"{a} {t:.3g} ms ({t / s:.2f}x the next)" for a, t, s in arms)
    return (f"- **Position, known model, speed:** `{best}`, the fastest at the median among the "
            f"methods solving the most targets on {len(arms)} of {len(folders)} arms ({ratio}; "
            "[real arms](#real-arms-random-position-targets)).  `methods.solve` calls it in one "
            "compiled call; `python -m study bench` times that against the Robotics Toolbox's "
            "ik_LM.")


def _eligible(s: pd.DataFrame) -> pd.DataFrame:
    """Methods of one (arm, system) whose success rate is at least the reference's."""
    ref = s[s.method == REFERENCE]
    floor = float(ref.success_rate.iloc[0]) if len(ref) else 0.0
    return s[s.success_rate >= floor - 1e-12]


def _success(r: Any) -> str:
    return f"{r.success_rate:.0%} [{r.success_ci_low:.0%}, {r.success_ci_high:.0%}]"


def suite_lines(ctx: IndexContext) -> list[str]:
    """Straightness on the known system; observations on the unknown and Broyden systems."""
    summary = ctx.tables.get("suite_summary")
    if summary is None or not len(summary):
        return []
    s = summary[summary.split == "evaluation"] if "split" in summary.columns else summary
    p90 = _col(s, "segment_deviation_p90_m", "deviation_p90_m")
    link = "[suite summary](suite/summary.md)"
    lines = []
    known = []
    for arm, g in s[s.system == "known"].groupby("arm", sort=False):
        e = _eligible(g)
        if len(e):
            b = e.sort_values(p90).iloc[0]
            known.append(f"{arm}: `{b.method}` {b[p90] * 1e3:.1f} mm at {_success(b)} success")
    if known:
        lines.append("- **Position, known model, straight path:** smallest p90 path deviation "
                     f"among the methods succeeding at least as often as `{REFERENCE}`: "
                     + "; ".join(known) + f" ({link}).")
    for system, what in (("unknown", "unknown model, finite differences"),
                         ("broyden", "unknown model, secant updates (Broyden)")):
        parts = []
        for arm, g in s[s.system == system].groupby("arm", sort=False):
            e = _eligible(g)
            if len(e):
                b = e.sort_values(["observations_median", p90]).iloc[0]
                parts.append(f"{arm}: `{b.method}`, median {b.observations_median:g} observations, "
                             f"p90 deviation {b[p90] * 1e3:.1f} mm, success {_success(b)}")
        if parts:
            lines.append(f"- **Position, {what}:** fewest observations among the methods "
                         f"succeeding at least as often as `{REFERENCE}`: " + "; ".join(parts)
                         + f" ({link}).")
    return lines


def noisy_line(ctx: IndexContext) -> str | None:
    """The noisy plant: the cheapest cell whose interval supports the goal, per arm."""
    res = ctx.tables.get("robustness")
    if not res:
        return None
    ev = res.get("evidence") or {}
    summary, spec = (ev["summary"], ev["spec"]) if ev.get("summary") is not None else (
        res["summary"], res["spec"])
    from study.robustness import GOAL_OBSERVATIONS, GOAL_SUCCESS

    e = spec.goal_model_error
    g = summary[(summary.noise_m == spec.goal_noise_m) & (summary.length_sigma_m == e[0])
                & (summary.offset_sigma_deg == e[1])]
    parts = []
    for arm, a in g.groupby("arm", sort=False):
        ok = a[(a.success_low >= GOAL_SUCCESS) & (a.observations_vs_exact <= GOAL_OBSERVATIONS)]
        if len(ok):
            b = ok.sort_values("observations_median").iloc[0]
            parts.append(f"{arm}: `{b.method}` on `{b.jacobian}`, {b.successes}/{b.targets} "
                         f"[{b.success_low:.1%}, {b.success_high:.1%}], median "
                         f"{b.observations_median:g} observations")
        else:
            b = a.sort_values(["success_low", "observations_median"],
                              ascending=[False, True]).iloc[0]
            parts.append(f"{arm}: no combination proven ({int(b.targets)} targets); best "
                         f"`{b.method}` on `{b.jacobian}`, {b.successes}/{b.targets} "
                         f"[{b.success_low:.1%}, {b.success_high:.1%}]")
    if not parts:
        return None
    return (f"- **Noisy plant, slightly wrong model** (sigma = {spec.goal_noise_m * 1e3:g} mm, "
            f"{e[0] * 1e3:g} mm / {e[1]:g} deg): fewest observations with success >= "
            f"{GOAL_SUCCESS:.0%} supported by its Wilson interval: " + "; ".join(parts)
            + " ([robustness](#robustness-noisy-sensor-slightly-wrong-model)).")


def render(ctx: IndexContext) -> str | None:
    lines = [x for x in [speed_line(ctx), *suite_lines(ctx), noisy_line(ctx)] if x]
    if not lines:
        return None
    lines.append("- **Pose targets** (position and orientation): `methods.solve(arm, target, "
                 "rotation=R)` runs the same compiled `kernel-lm`; this run measures position "
                 "targets only, `python -m study bench` times pose against ik_LM.")
    return "\n".join(["## Which formulation when\n",
                      "Each line is read from a table of this run (linked).\n", *lines])

