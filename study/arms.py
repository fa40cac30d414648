"""The real arms: a small random-target sweep per arm (``[arms]`` of the config) into
``out/arms/ARM`` (:mod:`study.sweep`), and index.md's section on them: one table and verdict per
arm, read from its summary.csv, and a verdict over the arms."""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

import pandas as pd

import methods
from study.index import IndexContext
from study.progress import Progress
from study.report import markdown_table
from study.section import Section
from study.sweep import run_sweep
from study.sweep.report import P95_MIN_TARGETS


def run_arm_sweeps(spec: dict[str, Any], out: Path, progress: Progress | None = None
                   ) -> dict[str, Path]:
    """A fresh small sweep per real arm (``[arms]`` of the config) into ``out/ARM``."""
    results = {}
    for arm in spec["names"]:
        folder = out / arm
        if folder.exists():  # a fresh run: never resume from files an older code wrote
            shutil.rmtree(folder)
        run_sweep(arm, "position", spec["targets"], spec["seed"], spec["methods"], folder,
                  restarts=spec["restarts"], max_iter=spec["max_iter"], tol=spec["tol"],
                  jobs=1, keep_store=False)  # one process: undisturbed times per solve
        results[arm] = folder
        if progress:
            progress.step()
    return results


def section(cfg: dict[str, Any], out: Path, progress: bool = False) -> Section:
    """The real-arm sweeps (:func:`run_arm_sweeps`) into ``out/ARM`` with a progress line."""
    t = time.perf_counter()
    bar = Progress("real-arm sweeps", len(cfg["arms"]["names"]), "arms", enabled=progress)
    folders = run_arm_sweeps(cfg["arms"], out, bar)
    bar.close()
    return Section("arms", {"arms": folders},
                   [f for folder in folders.values() for f in folder.iterdir()],
                   {"arm sweeps": time.perf_counter() - t})


def arm_table(folder: Path) -> tuple[pd.DataFrame, int]:
    """One arm's table (from its summary.csv and sweep.csv) and the number of targets.

    Below :data:`P95_MIN_TARGETS` targets the time spread is the slowest solve, not a p95."""
    summary = pd.read_csv(folder / "summary.csv")
    n = int(summary.targets.max())
    table = pd.DataFrame({
        "method": summary.method,
        "solved": [f"{int(round(r.success_rate * r.targets))}/{r.targets}"
                   for r in summary.itertuples()],
        "success [%]": (100 * summary.success_rate).round(1),
        "joint updates (median)": summary.joint_updates_median,
        "Jacobian updates (median)": summary.jacobian_updates_median,
        "time per solve, median [ms]": (1e3 * summary.wall_time_s_median).round(3),
    })
    if n >= P95_MIN_TARGETS:
        table["p95 [ms]"] = (1e3 * summary.wall_time_s_p95).round(3)
    else:
        table["slowest [ms]"] = (1e3 * summary.wall_time_s_max).round(3)
    table["limit violations"] = summary.limit_violations
    return table, n


def _external(label: str) -> bool:
    try:
        return methods.entry(label.partition(":")[0]).external
    except methods.MethodError:
        return True


def _arm_verdict(arm: str, table: pd.DataFrame, ref: str = "rtb-lm"
                 ) -> tuple[str, str | None, tuple[str, float] | None]:
    """A sentence computed from one arm's table, the fastest method among those with the best
    success rate (None unless that rate is 100 %), and the fastest of ikreform's own methods
    with its median time relative to that fastest method."""
    med = "time per solve, median [ms]"
    best_rate = table["success [%]"].max()
    top = table[table["success [%]"] == best_rate]
    fastest = top.sort_values(med).iloc[0]
    failing = table[table["success [%]"] < 100]
    text = (f"**Verdict ({arm}).** {len(top)} of {len(table)} methods solve "
            f"{best_rate:g} % of the targets; among them `{fastest.method}` has the lowest median "
            f"time ({fastest[med]:g} ms)")
    refs = table[table.method == ref]
    if len(refs) and fastest.method != ref:
        r = float(refs[med].iloc[0])
        text += f", {fastest[med] / r:.2f}× `{ref}`'s {r:g} ms"
    own = top[[not _external(m) for m in top.method]]
    ours = None
    if len(own):
        o = own.sort_values(med).iloc[0]
        ours = (str(o.method), float(o[med] / fastest[med]))
        if o.method != fastest.method:
            text += (f"; the fastest of ikreform's own methods is `{o.method}` at {o[med]:g} ms, "
                     f"{ours[1]:.2f}× that")
    fewest = table.sort_values("joint updates (median)").iloc[0]
    text += (f"; the fewest joint updates at the median are `{fewest.method}`'s "
             f"{fewest['joint updates (median)']:g}")
    if len(failing):
        text += "; below 100 %: " + ", ".join(
            f"`{m}` {v:g} %" for m, v in zip(failing.method, failing["success [%]"]))
    viol = table[table["limit violations"] > 0]
    if len(viol):
        text += "; limit violations: " + ", ".join(f"`{m}`" for m in viol.method)
    return text + ".", (fastest.method if best_rate == 100 else None), ours


def arms_overall(ctx: IndexContext) -> tuple[str, list[str]]:
    folders = ctx.tables["arms"]
    winners, verdicts, ours = [], [], []
    for arm, folder in folders.items():
        table, _ = arm_table(folder)
        v, w, o = _arm_verdict(arm, table)
        verdicts.append(v)
        winners.append(w)
        if o:
            ours.append(o)
    counts = pd.Series([w for w in winners if w]).value_counts()
    n = len(folders)
    if len(counts):
        text = ("the fastest method at the median among those solving every target is "
                + "; ".join(f"`{m}` on {k} of {n} arm(s)" for m, k in counts.items()) + ".")
    else:
        text = f"no method solves every target on any of the {n} arm(s)."
    if ours:
        own = pd.Series([m for m, _ in ours]).value_counts()
        ratios = [r for _, r in ours]
        text += ("  The fastest of ikreform's own methods among the best-solving: "
                 + "; ".join(f"`{m}` on {k} arm(s)" for m, k in own.items())
                 + (" (the fastest method there)." if max(ratios) <= 1.0 else
                    f", at {min(ratios):.2f}–{max(ratios):.2f}× the fastest method's median time."))
    return text, verdicts


def _default_note(specs: list[str]) -> str:
    """What the rows of :func:`methods.solve`'s default method are, when the sweeps ran them."""
    from methods.solve import DEFAULT_METHOD

    from study.sweep import ONE_CALL

    one = DEFAULT_METHOD + ONE_CALL
    if one not in specs and DEFAULT_METHOD not in specs:
        return (f"  `methods.solve`'s default, `{DEFAULT_METHOD}`, is not in this run's list "
                "(`[arms] methods`).")
    text = f"  `{DEFAULT_METHOD}` is what `methods.solve` runs by default (compiled, numba)"
    if one in specs:
        text += (f"; `{one}` calls it as a user does, `methods.solve(arm, target, q0=..., "
                 "restarts=0, ...)` per attempt (the one-call fast path the bench times)")
    if DEFAULT_METHOD in specs:
        text += f"; `{DEFAULT_METHOD}` calls the registered method, as every other row is called"
    return text + "."


def render(ctx: IndexContext) -> str | None:
    if "arms" not in ctx.tables:
        return None
    spec, folders = ctx.cfg["arms"], ctx.tables["arms"]
    lines = ["## Real arms: random position targets\n",
             f"Each arm: {spec['targets']} targets, FK of configurations drawn uniformly within "
             f"the joint limits (seed {spec['seed']}); the same random starts for every method, "
             f"up to {spec['restarts']} restarts of at most {spec['max_iter']} joint updates; "
             f"success is judged by the study (independent FK error < {spec['tol']:g} m, q within "
             "the limits).  The peers in the list (pink; the Robotics Toolbox's C++ ik_LM as "
             "`rtb-lm`) run, when installed, in the same process on the same targets."
             + (f"  With {spec['targets']} targets a 95th percentile is close to the slowest "
                "solve, so the tables show the median and the slowest solve."
                if spec["targets"] < P95_MIN_TARGETS else "")
             + "  Larger sweeps: `python -m study sweep`; the median-time ratio to ik_LM: "
             "`python -m study bench`." + _default_note(spec["methods"]), ""]
    overall, verdicts = arms_overall(ctx)
    for (arm, folder), verdict in zip(folders.items(), verdicts):
        rel = folder.relative_to(ctx.out)
        table, _ = arm_table(folder)
        summary = pd.read_csv(folder / "summary.csv")
        missing = [m for m in spec["methods"] if m not in set(summary.method)]
        lines += [f"### {arm}\n", markdown_table(table), ""]
        if missing:
            lines += [f"Not run here: {', '.join(f'`{m}`' for m in missing)} (why: "
                      f"[{rel}/summary.md]({rel}/summary.md)).", ""]
        lines += [f"Details: [{rel}/summary.md]({rel}/summary.md), "
                  f"![success]({rel}/success_vs_budget.png) ![time]({rel}/wall_time.png)", "",
                  verdict, ""]
    lines.append(f"**Verdict over the {len(folders)} arm(s).** " + overall[0].upper() + overall[1:]
                 + "  Times on a busy machine drift; counts and success rates do not.")
    return "\n".join(lines)
