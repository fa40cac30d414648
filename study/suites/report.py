"""Suite tables, head-to-head, Pareto fronts over the suite, figures and the index section.

Everything here is computed from the run rows of :mod:`study.suites.suite` (``runs.csv``), never kept
apart.  Per (arm, split, system, method label) over all its scenarios (failed runs included:
their counts and deviation are what the run cost and did):

- ``success_rate`` and its bootstrap 95 % interval;
- median and p90 (numpy's linear quantile) of joint, Jacobian and secant updates,
  observations, the path measures of :func:`methods.path.path_metrics` (largest deviation from
  the start-target segment and from the infinite line [m], overshoot beyond the target [m],
  path length / line length), final error [m] and wall time per solve [s];
- bootstrap 95 % intervals of the success rate and of the medians: ``bootstrap`` resamples of
  the scenarios with replacement, drawn by ``numpy.random.default_rng(bootstrap_seed)`` as
  one (bootstrap x scenarios) index matrix per group, the 2.5 and 97.5 percentiles of the
  resampled statistic.

Head-to-head with ``newton-adaptive`` (the paper's controllable h) per scenario: the ratios
joint / joint_ref, Jacobian / Jacobian_ref and deviation / deviation_ref (median, p10, p90) and
the fraction of scenarios where both succeed and the method is at least as straight with
<= 1/10 of the joint and <= 1/20 of the Jacobian updates.

Standalone (a larger suite, e.g. the 200-scenario evidence run):
``python -m study.suites.report --config study/suite_large.toml --out reports/suite_large``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import methods  # noqa: E402

from . import shifted  # noqa: E402
from study.report import write_table  # noqa: E402
from study.section import Section  # noqa: E402
from study.style import style  # noqa: E402
from .suite import run_count as suite_run_count  # noqa: E402
from .suite import run_suite  # noqa: E402

REFERENCE = "newton-adaptive"
GROUP = ["arm", "split", "system", "label"]
#: (runs.csv column, summary column stem, unit suffix)
METRICS = [("joint_updates", "joint_updates", ""), ("jacobian_updates", "jacobian_updates", ""),
           ("secant_updates", "secant_updates", ""), ("observations", "observations", ""),
           ("deviation_m", "deviation", "_m"), ("line_deviation_m", "line_deviation", "_m"),
           ("overshoot_m", "overshoot", "_m"), ("length_ratio", "length_ratio", ""),
           ("final_error_m", "final_error", "_m"),
           ("wall_time_s", "time", "_s")]
CI_METRICS = ("joint_updates", "jacobian_updates", "observations", "deviation_m")
#: swept parameter -> (scale, unit) of its label in pareto.png (lengths in mm; h a fraction)
PARAM_UNITS = {"orbit_tol": (1e3, "mm"), "pred_tol": (1e3, "mm"), "corridor": (1e3, "mm"),
               "rho": (1e3, "mm"), "delta": (1e3, "mm"), "h": (1.0, "of the step")}


def _stem(col: str) -> tuple[str, str]:
    for c, stem, unit in METRICS:
        if c == col:
            return stem, unit
    raise KeyError(col)


def bootstrap_ci(values: np.ndarray, stat, n: int, rng: np.random.Generator
                 ) -> tuple[float, float]:
    """(2.5 %, 97.5 %) percentiles of ``stat`` over ``n`` resamples (rows of one index
    matrix drawn from ``rng``)."""
    values = np.asarray(values, float)
    idx = rng.integers(0, values.size, size=(n, values.size))
    s = stat(values[idx], axis=1)
    lo, hi = np.percentile(s, [2.5, 97.5])
    return float(lo), float(hi)


def summarize(runs: pd.DataFrame, n_boot: int = 1000, seed: int = 0) -> pd.DataFrame:
    """One row per (arm, split, system, label): see the module docstring for the columns.

    The bootstrap of a group draws, in this order, one index matrix for the success rate and
    one per :data:`CI_METRICS` entry from ``default_rng([seed, group number])``.
    """
    rows = []
    for g, (key, d) in enumerate(runs.groupby(GROUP, sort=True)):
        d = d.sort_values("scenario")
        row = dict(zip(GROUP, key))
        row["method"] = d["method"].iloc[0]
        row["scenarios"] = len(d)
        succ = d["success"].astype(bool).to_numpy(float)
        row["success_rate"] = float(succ.mean())
        rng = np.random.default_rng([seed, g])
        row["success_ci_low"], row["success_ci_high"] = bootstrap_ci(succ, np.mean, n_boot, rng)
        for col, stem, unit in METRICS:
            v = d[col].to_numpy(float)
            row[f"{stem}_median{unit}"] = float(np.median(v))
            row[f"{stem}_p90{unit}"] = float(np.quantile(v, 0.9))
            if col in CI_METRICS:
                lo, hi = bootstrap_ci(v, np.median, n_boot, rng)
                row[f"{stem}_median_ci_low{unit}"], row[f"{stem}_median_ci_high{unit}"] = lo, hi
        rows.append(row)
    return pd.DataFrame(rows)


LEAD = ["arm", "system", "method", "label", "split", "scenarios", "success_rate",
        "joint_updates_median", "jacobian_updates_median", "deviation_median_m", "deviation_p90_m"]


def ordered(summary: pd.DataFrame) -> pd.DataFrame:
    return summary[LEAD + [c for c in summary.columns if c not in LEAD]]


def head_to_head(runs: pd.DataFrame, reference: str = REFERENCE) -> pd.DataFrame:
    """Per (arm, split, system, label != reference): the per-scenario comparison with the
    reference's default run (module docstring)."""
    ref = runs[runs["label"] == reference]
    key = ["arm", "split", "system", "scenario"]
    m = runs[runs["label"] != reference].merge(ref[key + ["joint_updates", "jacobian_updates",
                                                          "deviation_m", "success"]],
                                               on=key, suffixes=("", "_ref"))
    rows = []
    for k, d in m.groupby(GROUP, sort=True):
        ratios = {"joint": d.joint_updates / d.joint_updates_ref.clip(lower=1),
                  "jacobian": d.jacobian_updates / d.jacobian_updates_ref.clip(lower=1),
                  "deviation": d.deviation_m / d.deviation_m_ref.clip(lower=1e-12)}
        wins = (d.success & d.success_ref & (d.deviation_m <= d.deviation_m_ref)
                & (10 * d.joint_updates <= d.joint_updates_ref)
                & (20 * d.jacobian_updates <= d.jacobian_updates_ref))
        row = dict(zip(GROUP, k), scenarios=len(d), fraction_straighter_and_cheaper=float(wins.mean()))
        for name, r in ratios.items():
            row[f"{name}_ratio_median"] = float(np.median(r))
            row[f"{name}_ratio_p10"] = float(np.quantile(r, 0.1))
            row[f"{name}_ratio_p90"] = float(np.quantile(r, 0.9))
        rows.append(row)
    columns = GROUP + ["scenarios", "fraction_straighter_and_cheaper"] + [
        f"{n}_ratio_{q}" for n in ("joint", "jacobian", "deviation") for q in ("median", "p10", "p90")]
    return pd.DataFrame(rows, columns=columns)   # no rows without the reference: the columns still


# ---------------------------------------------------------------------------- Pareto
def pareto_points(par: pd.DataFrame) -> pd.DataFrame:
    """One point per swept (method, parameter, value): medians over its scenarios."""
    rows = []
    for (name, key, value), d in par.groupby(["method", "parameter", "value"], sort=False):
        rows.append({"method": name, "parameter": key, "value": value, "scenarios": len(d),
                     "success_rate": float(d.success.mean()),
                     "deviation_median_m": float(d.deviation_m.median()),
                     "deviation_p90_m": float(d.deviation_m.quantile(0.9)),
                     "jacobian_updates_median": float(d.jacobian_updates.median()),
                     "joint_updates_median": float(d.joint_updates.median()),
                     "default": _is_default(name, key, value)})
    return pd.DataFrame(rows)


def _is_default(name: str, key: str, value: Any) -> bool:
    try:
        return bool(np.isclose(float(methods.parameters(name)[key]), float(value)))
    except (TypeError, ValueError, KeyError):
        return False


def non_dominated(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Indices of the points no other point dominates (<= in both, < in one), by x."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    keep = []
    for i in range(x.size):
        dom = (x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i]))
        if not dom.any():
            keep.append(i)
    keep = np.array(keep, int)
    return keep[np.lexsort((y[keep], x[keep]))] if keep.size else keep


def pareto_figure(points: pd.DataFrame, path: Path, split: str) -> Path:
    """Two panels (median and p90 deviation against median Jacobian updates), one marker per
    swept point, its parameter value as label, defaults ringed, the non-dominated front as a
    staircase."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharey=True)
    for ax, col in zip(axes, ("deviation_median_m", "deviation_p90_m")):
        ring_label = "default parameter"   # on the first ring drawn in each panel
        for name, d in points.groupby("method", sort=False):
            st = style(name)
            key = str(d.parameter.iloc[0])
            scale, unit = PARAM_UNITS.get(key, (1.0, ""))
            ax.scatter(d[col] * 1e3, d.jacobian_updates_median, color=st["color"],
                       marker=st["marker"], s=30, zorder=3,
                       label=f"{name}, labelled by {key}" + (f" [{unit}]" if unit else ""))
            for r in d.itertuples():
                ax.annotate(f"{float(r.value) * scale:g}" + (f" {unit}" if unit else ""),
                            (getattr(r, col) * 1e3, r.jacobian_updates_median),
                            fontsize=8, color=st["color"], xytext=(4, 3),
                            textcoords="offset points")
            dd = d[d["default"]]
            if len(dd):
                ax.scatter(dd[col] * 1e3, dd.jacobian_updates_median, s=160, facecolors="none",
                           edgecolors="k", zorder=4, label=ring_label)
                ring_label = "_nolegend_"
        front = non_dominated(points[col].to_numpy(), points.jacobian_updates_median.to_numpy())
        f = points.iloc[front]
        ax.step(f[col] * 1e3, f.jacobian_updates_median, where="post", color="k", lw=1.2,
                ls="--", label="non-dominated front", zorder=2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"{'median' if 'median' in col else 'p90'} largest path deviation [mm]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("median Jacobian updates [count]")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"each method swept over its own parameter, paper arm, known system, {split} split")
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------- goal
def goal_table(summary: pd.DataFrame, method: str, split: str = "evaluation",
               reference: str = REFERENCE, runs: pd.DataFrame | None = None,
               shifted: pd.DataFrame | None = None) -> pd.DataFrame:
    """The goal for ``method`` (default parameters) on ``split``, segment deviation: one row
    per criterion with the value, the bound and whether it is met.

    From the suite ``summary``: the paper arm's known-system criteria (success, median and p90
    deviation against ``reference``, median joint <= 48 and Jacobian <= 10 updates), its
    unknown-system median observations <= 100, its Broyden-system success >= 95 % and p90
    deviation <= 2x the known system's, and each real arm of the suite (success >= 95 % and
    >= the reference's, p90 deviation <= its).  From the suite ``runs``: converged runs of
    ``method`` that overshoot the target by more than their tol (bound 0).  From the
    ``shifted`` family table (:func:`study.suites.shifted.shifted_table`), when given: on the paper
    arm's families (known system) success >= the reference's and median deviation <= its; on
    each real arm's ``band`` and ``long`` families the real-arm criteria; and its converged
    runs that overshoot.
    """
    s = summary[summary.split == split].set_index(["arm", "system", "label"])
    rows = []

    def add(what: str, value: float, bound: float, ok: bool) -> None:
        rows.append({"criterion": what, "value": value, "bound": bound, "met": bool(ok)})

    def get(arm, system, label, col):
        try:
            return float(s.loc[(arm, system, label), col])
        except KeyError:
            return float("nan")

    arms = sorted({a for a, _, _ in s.index})
    if "paper" in arms:
        v, b = get("paper", "known", method, "success_rate"), get("paper", "known", reference,
                                                                   "success_rate")
        add("paper known: success >= reference's", v, b, v >= b)
        for col, what in (("deviation_median_m", "paper known: median deviation <= reference's [m]"),
                          ("deviation_p90_m", "paper known: p90 deviation <= reference's [m]")):
            v, b = get("paper", "known", method, col), get("paper", "known", reference, col)
            add(what, v, b, v <= b)
        v = get("paper", "known", method, "joint_updates_median")
        add("paper known: median joint updates <= 48", v, 48, v <= 48)
        v = get("paper", "known", method, "jacobian_updates_median")
        add("paper known: median Jacobian updates <= 10", v, 10, v <= 10)
        v = get("paper", "unknown", method, "observations_median")
        add("paper unknown: median observations <= 100", v, 100, v <= 100)
        v = get("paper", "broyden", method, "success_rate")
        if v == v:
            add("paper Broyden: success >= 0.95", v, 0.95, v >= 0.95)
            v, b = (get("paper", "broyden", method, "deviation_p90_m"),
                    2 * get("paper", "known", method, "deviation_p90_m"))
            add("paper Broyden: p90 deviation <= 2x known's [m]", v, b, v <= b)

    def real(arm: str, where: str, succ: float, ref_succ: float, p90: float, ref_p90: float) -> None:
        add(f"{arm} {where}: success >= 0.95", succ, 0.95, succ >= 0.95)
        add(f"{arm} {where}: success >= reference's", succ, ref_succ, succ >= ref_succ)
        add(f"{arm} {where}: p90 deviation <= reference's [m]", p90, ref_p90, p90 <= ref_p90)

    for arm in arms:
        if arm != "paper":
            real(arm, "known (suite band)", get(arm, "known", method, "success_rate"),
                 get(arm, "known", reference, "success_rate"),
                 get(arm, "known", method, "deviation_p90_m"),
                 get(arm, "known", reference, "deviation_p90_m"))
    if runs is not None and len(runs):
        r = runs[(runs.split == split) & (runs.label == method) & runs.success.astype(bool)]
        n = int((r.overshoot_m > r.tol_m).sum())
        add(f"suite: converged runs past the target by more than tol (of {len(r)})", n, 0, n == 0)
    if shifted is not None and len(shifted):
        sh = shifted[(shifted.label == method)]
        for r in sh[(sh.arm == "paper") & (sh.system == "known")].itertuples():
            add(f"paper {r.family}: success >= reference's", r.success_rate, r.ref_success_rate,
                r.success_rate >= r.ref_success_rate)
            add(f"paper {r.family}: median deviation <= reference's [m]", r.deviation_median_m,
                r.ref_deviation_median_m, r.deviation_median_m <= r.ref_deviation_median_m)
        for r in sh[(sh.arm != "paper") & sh.family.isin(["band", "long"])].itertuples():
            real(r.arm, f"{r.family} tol {r.tol_m:g}", r.success_rate, r.ref_success_rate,
                 r.deviation_p90_m, r.ref_deviation_p90_m)
        n = int(sh.converged_overshooting.sum())
        add("shifted: converged runs past the target by more than tol", n, 0, n == 0)
    return pd.DataFrame(rows)


def _fmt(v: float, unit: str = "") -> str:
    if unit == "mm":
        return f"{v * 1e3:.1f} mm"
    if unit == "%":
        return f"{v * 100:.0f} %"
    return f"{v:g}"


def past_target_counts(runs: pd.DataFrame, split: str = "evaluation") -> dict[tuple, int]:
    """Per (arm, system, label): converged runs whose overshoot exceeds their tol."""
    r = runs[(runs.split == split) & runs.success.astype(bool) & (runs.overshoot_m > runs.tol_m)]
    return {k: int(v) for k, v in r.groupby(["arm", "system", "label"]).size().items()}


def markdown(summary: pd.DataFrame, h2h: pd.DataFrame, goal: pd.DataFrame, suite: dict[str, Any],
            method: str, folder: str = "suite", past_target: dict[tuple, int] | None = None) -> str:
    """The index section (Markdown) computed from the tables: evaluation split first."""
    ev = summary[summary.split == "evaluation"]
    n_eval, n_tune = suite["evaluation"], suite["tuning"]
    lines = ["## Results over scenario suites (evaluation split)", "",
             f"Each arm's suite draws seeded (start, target) pairs ({n_eval} evaluation scenarios "
             f"per arm, seeds {suite['evaluation_seed']}..{suite['evaluation_seed'] + n_eval - 1}; "
             f"defaults may only be picked on the {n_tune}-scenario tuning split, seeds "
             f"{suite['tuning_seed']}..{suite['tuning_seed'] + n_tune - 1}). Medians and p90 are over "
             "all scenarios, failures included; the path's deviation from the start-target "
             "segment is sampled at "
             f"{suite['deviation_samples']} points per joint-space segment. "
             f"Tables: [summary]({folder}/summary.md), "
             + (f"[head-to-head]({folder}/head_to_head.md), " if len(h2h) else "") +
             f"[runs]({folder}/runs.csv). A small suite keeps `python -m study run` quick; medians "
             "over a few dozen scenarios move by a few units between seeds (see the intervals in the "
             "summary). The larger evidence run: `python -m study.suites.report --config "
             "study/suite_large.toml --out reports/suite_large` (200 evaluation scenarios per arm).", ""]
    hdr = ("| arm | system | method | success | joint upd. (median) | Jacobian upd. (median) "
           "| observations (median) | deviation median | deviation p90 | overshoot p90 "
           "| converged past target |")
    lines += [hdr, "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    past = past_target if past_target is not None else {}
    for r in ev.sort_values(["arm", "system", "label"]).itertuples():
        lines.append(f"| {r.arm} | {r.system} | {r.label} | {_fmt(r.success_rate, '%')} "
                     f"[{_fmt(r.success_ci_low, '%')}, {_fmt(r.success_ci_high, '%')}] "
                     f"| {r.joint_updates_median:g} | {r.jacobian_updates_median:g} "
                     f"| {r.observations_median:g} | {_fmt(r.deviation_median_m, 'mm')} "
                     f"| {_fmt(r.deviation_p90_m, 'mm')} | {_fmt(r.overshoot_p90_m, 'mm')} "
                     f"| {past.get((r.arm, r.system, r.label), 0)} |")
    lines += ["", "Brackets: bootstrap 95 % interval of the success rate. Deviation: the largest "
              "distance of the sampled end-point path from the closed start-target segment; "
              "overshoot: its largest progress beyond the target along the line; the last "
              "column counts converged runs past the target by more than their tol. The "
              "distance from the infinite line is `line_deviation_*` in the summary.", "",
              "Where the defaults come from: `corridor-line`'s were picked by hand on the paper "
              "arm's tuning split (100 scenarios, seeds 1000-1099, known system; about 20 settings, "
              "the one with median joint updates <= 48 and Jacobian updates <= 10 whose median and p90 "
              "deviation stayed farthest below newton-adaptive's; its cap at the target was added later "
              "with the parameters kept and re-checked on the same split; its docstring says so). "
              "`corridor-qp`'s and `newton-adaptive`'s were chosen on the paper's own scenario "
              "(Table 2), not on a split: the evaluation split is fresh to all three.", ""]
    if len(goal):
        met = int(goal.met.sum())
        lines += [f"**Goal for `{method}` (default parameters, evaluation split): "
                  f"{met} of {len(goal)} criteria met.**", "",
                  "| criterion | value | bound | met |", "|---|---:|---:|---|"]
        for r in goal.itertuples():
            unit = "mm" if "[m]" in r.criterion else ("%" if "success" in r.criterion else "")
            lines.append(f"| {r.criterion.replace(' [m]', '')} | {_fmt(r.value, unit)} "
                         f"| {_fmt(r.bound, unit)} | {'yes' if r.met else 'no'} |")
        lines.append("")
    hh = h2h[(h2h.split == "evaluation") & (h2h.system == "known")]
    if len(hh):
        lines += ["Head-to-head with `newton-adaptive` per scenario (known system): share of "
                  "scenarios at least as straight with <= 1/10 of its joint and <= 1/20 of its "
                  "Jacobian updates, and the median [p10, p90] of the ratios.", "",
                  "| arm | method | straighter and cheaper | joint ratio | Jacobian ratio "
                  "| deviation ratio |", "|---|---|---:|---:|---:|---:|"]
        for r in hh.sort_values(["arm", "label"]).itertuples():
            cells = [f"{getattr(r, f'{k}_ratio_median'):.3g} [{getattr(r, f'{k}_ratio_p10'):.3g}, "
                     f"{getattr(r, f'{k}_ratio_p90'):.3g}]" for k in ("joint", "jacobian", "deviation")]
            lines.append(f"| {r.arm} | {r.label} | {_fmt(r.fraction_straighter_and_cheaper, '%')} "
                         f"| {' | '.join(cells)} |")
        lines.append("")
    paper = summary[(summary.split == "paper") & (summary.system == "known")]
    if len(paper):
        lines += ["The paper's own scenario (known system), one member reported apart: " + "; ".join(
            f"`{r.label}` {r.joint_updates_median:g} / {r.jacobian_updates_median:g} updates, "
            f"{_fmt(r.deviation_median_m, 'mm')}" for r in paper.itertuples()) + ".", ""]
    lines += [f"![Pareto fronts over the suite]({folder}/pareto.png)", ""]
    return "\n".join(lines)


# ---------------------------------------------------------------------------- writing
def run_count(cfg: dict[str, Any]) -> int:
    """How many runs :func:`write_suite` makes (its progress line's total)."""
    return suite_run_count(cfg)


def write_suite(cfg: dict[str, Any], out: Path, log=None, progress=None
                ) -> tuple[list[Path], str, dict]:
    """Run the configured suite, write ``out`` (runs, summary, head-to-head, Pareto table and
    figure); returns (files written, the index section text, the tables by name).
    ``progress(i)``: called after every run (:func:`study.suites.suite.run_suite`)."""
    suite = cfg["suite"]
    out.mkdir(parents=True, exist_ok=True)
    runs, par = run_suite(cfg, log=log, progress=progress)
    written = []
    runs.to_csv(out / "runs.csv", index=False)
    written.append(out / "runs.csv")
    summary = ordered(summarize(runs, int(suite["bootstrap"]), int(suite["bootstrap_seed"])))
    written += write_table(summary, out, "summary", "Suite summary per arm, split, system, method")
    h2h = head_to_head(runs)
    if len(h2h):
        written += write_table(h2h, out, "head_to_head", "Head-to-head with newton-adaptive")
    tables = {"suite_runs": runs, "suite_summary": summary, "suite_head_to_head": h2h}
    if len(par):
        par.to_csv(out / "pareto_runs.csv", index=False)
        written.append(out / "pareto_runs.csv")
        points = pareto_points(par)
        written += write_table(points, out, "pareto", "Pareto points over the evaluation split")
        written.append(pareto_figure(points, out / "pareto.png", "evaluation"))
        tables["suite_pareto"] = points
    method = suite["goal_method"]
    fam = shifted.read_committed(cfg)
    goal = goal_table(summary, method, runs=runs, shifted=fam)
    written += write_table(goal, out, "goal", f"The goal for {method}")
    tables["suite_goal"] = goal
    text = markdown(summary, h2h, goal, suite, method, folder=out.name,
                   past_target=past_target_counts(runs))
    committed = cfg["shifted"]["committed"]
    if fam is not None:
        table = (shifted.REPO / committed).with_suffix(".md").resolve()
        index_dir = out.resolve().parent    # the section goes into the index beside ``out``
        if table.is_relative_to(index_dir):
            text += "\n" + shifted.section(fam, method, table.relative_to(index_dir).as_posix())
        else:
            text += "\n" + shifted.section(fam, method, Path(committed).with_suffix(".md").as_posix(),
                                            linked=False)
        tables["suite_shifted"] = fam
    else:
        text += ("\nShifted scenario families: not generated (`python -m study.suites.shifted --config "
                 f"study/shifted.toml --out {Path(committed).parent}`).\n")
    return written, text, tables


def section(cfg: dict[str, Any], out: Path, progress: bool = False) -> Section:
    """The scenario suites into ``out`` (:func:`write_suite`) with a progress line of runs;
    the index section's Markdown is the table ``suite_section``."""
    from study.progress import Progress

    t = time.perf_counter()
    bar = Progress("scenario suites", run_count(cfg), "runs", enabled=progress)
    files, text, tables = write_suite(cfg, out, progress=lambda _i: bar.step())
    bar.close()
    return Section("suites", {"suite_section": text, **tables}, files,
                   {"scenario suites": time.perf_counter() - t})


def main(argv: list[str] | None = None) -> int:
    from study.config import ConfigError, load_config

    p = argparse.ArgumentParser(prog="python -m study.suites.report",
                                description="run a scenario suite and write its tables")
    p.add_argument("--config", help="TOML overriding study/default.toml (e.g. study/suite_large.toml)")
    p.add_argument("--out", default="reports/suite", help="output folder")
    args = p.parse_args(argv)
    try:
        cfg = load_config(args.config)
        t = time.perf_counter()
        from study.progress import Progress

        bar = Progress("scenario suites", run_count(cfg), "runs")
        files, text, _ = write_suite(cfg, Path(args.out), log=print,
                                     progress=lambda _i: bar.step())
        bar.close()
    except (ConfigError, methods.MethodError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    (Path(args.out) / "section.md").write_text(text + "\n")
    print(text)
    print(f"wrote {len(files) + 1} files to {args.out}/ in {time.perf_counter() - t:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
