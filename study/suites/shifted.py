"""Shifted scenario families: the suite's generator moved off its band, one family at a time.

A family (``[shifted.families.GROUP.NAME]``; an arm reads the group its ``[shifted.arm.ARM]``
names) changes what the suite draws (:mod:`study.suites.suite`):

- ``band_m`` [m] or ``band_reach`` (fractions of the arm's reach, :func:`study.suites.suite.arm_reach`):
  the straight-line length ||r_d - g(q0)|| (short and long lines);
- ``target_reach`` [lo, hi]: the target's distance from the first joint's origin, as a
  fraction of the reach (targets near the workspace boundary: [0.9, 1]);
- ``start_reach`` [lo, hi]: the same for the start's end point (a stretched start);
- ``start_rcond_max``: the start's 3 x n Jacobian has sigma_min / sigma_max at most this (a
  rank-deficient start; 0: no condition);
- ``tol`` [m] (0: the suite arm's tolerance; the tight-tolerance family sets it).

Scenario i of arm A, family F is drawn by ``numpy.random.default_rng([crc32(A), crc32(F),
seed])``, seed = ``evaluation_seed + i``: q0 uniform within the limits until it meets the start
conditions, then up to 50 draws of q1 until g(q1) meets the target and band conditions, else
a new q0 (at most ``max_draws`` starts; a family that admits no scenario is an error naming
arm, family and condition).  Every other setting (norm, stop test, limits, iteration cap) is the suite arm's.
The seeds are the suite's evaluation range, but the family in the generator's key makes the
scenarios fresh: nothing was tuned on them.

Runs are rows of :data:`study.suites.suite.RUN_COLUMNS` plus ``family``; :func:`shifted_table`
summarises them per (arm, family, system, label) with success, medians and p90 and the
comparison with ``newton-adaptive`` on the same scenarios.  Regenerate the committed run:
``python -m study.suites.shifted --config study/shifted.toml --out reports/suite_shifted``.
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

import methods

from .suite import SuiteError, SuiteScenario, arm_reach, method_specs, run_runs
from study.scenario import arm_named

REFERENCE = "newton-adaptive"
TARGETS_PER_START = 50
KEYS = ["arm", "family", "system", "label"]


#: the repository (the folder holding study/), which ``[shifted].committed`` is relative to
REPO = Path(__file__).resolve().parents[2]

def _base(arm: str) -> np.ndarray:
    a = arm_named(arm)
    a.fk(np.zeros(a.dof) if a.within_limits(np.zeros(a.dof)) else (a.lower + a.upper) / 2)
    return np.array(a.data.oMi[1].translation)   # the first joint's frame does not move


def _within(x: float, band: list[float] | tuple[float, ...]) -> bool:
    return not band or (band[0] <= x <= band[1])


def family_spec(cfg: dict[str, Any], arm: str, family: str) -> dict[str, Any]:
    """The family table arm ``arm`` uses for ``family`` (its group's)."""
    sh = cfg["shifted"]
    if arm not in sh["arm"]:
        raise SuiteError(f"shifted: no [shifted.arm.{arm}] table; arms configured: {sorted(sh['arm'])}")
    group = sh["arm"][arm]["group"]
    fams = sh["families"].get(group, {})
    if family not in fams:
        raise SuiteError(f"shifted.arm.{arm}: family {family!r} is not one of group {group!r}'s "
                         f"{sorted(fams)}")
    return fams[family]


def draw_family(arm: str, family: str, spec: dict[str, Any], seed: int, max_draws: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """(q0, target) of family ``family`` for ``seed`` (module docstring)."""
    a = arm_named(arm)
    R, base = arm_reach(arm), _base(arm)
    rng = np.random.default_rng([zlib.crc32(arm.encode()), zlib.crc32(family.encode()), int(seed)])
    rcond_max = float(spec.get("start_rcond_max", 0.0))
    if spec.get("band_m"):
        band = [float(v) for v in spec["band_m"]]
    elif spec.get("band_reach"):
        band = [float(v) * R for v in spec["band_reach"]]
    else:
        raise SuiteError(f"shifted.{arm}.{family}: give band_m [m] or band_reach")
    starts = 0
    for _ in range(int(max_draws)):
        q0 = a.random_configuration(rng)
        r0 = a.fk(q0)
        if not _within(float(np.linalg.norm(r0 - base)) / R, spec.get("start_reach", [])):
            continue
        if rcond_max > 0:
            s = np.linalg.svd(a.jacobian(q0), compute_uv=False)
            if not s[-1] <= rcond_max * s[0]:
                continue
        starts += 1
        for _ in range(TARGETS_PER_START):
            target = a.fk(a.random_configuration(rng))
            if (_within(float(np.linalg.norm(target - r0)), band)
                    and _within(float(np.linalg.norm(target - base)) / R,
                                spec.get("target_reach", []))):
                return q0, target
    raise SuiteError(f"shifted.{arm}.{family}: in {max_draws} start draws ({starts} meeting "
                     f"start_reach / start_rcond_max), no target met the band "
                     f"[{band[0]:g}, {band[1]:g}] m and target_reach {spec.get('target_reach', [])} "
                     f"(seed {seed})")


def suite_settings(cfg: dict[str, Any], arm: str) -> dict[str, Any]:
    """The suite arm's stop rule: tol, norm, stop test, iteration cap, limits."""
    suite, base = cfg["suite"], cfg["scenario"]
    if arm not in suite.get("arm", {}):
        raise SuiteError(f"shifted: arm {arm!r} has no [suite.arm.{arm}] table")
    spec = suite["arm"][arm]
    return dict(tol=float(spec["tol"]), norm=base["norm"],
                stop_test=spec.get("stop_test") or base["stop_test"],
                max_iter=int(base["max_iter"]), enforce_limits=bool(spec["enforce_limits"]))


def family_scenarios(cfg: dict[str, Any], arm: str, family: str) -> list[SuiteScenario]:
    """The evaluation scenarios of ``arm``'s family ``family``."""
    sh = cfg["shifted"]
    spec = family_spec(cfg, arm, family)
    like = suite_settings(cfg, arm)
    tol = float(spec.get("tol", 0.0)) or like["tol"]
    out = []
    for i in range(int(sh["evaluation"])):
        seed = int(sh["evaluation_seed"]) + i
        q0, target = draw_family(arm, family, spec, seed, int(sh["max_draws"]))
        out.append(SuiteScenario(arm, family, i, seed, tuple(map(float, q0)),
                                 tuple(map(float, target)), tol, like["norm"], like["stop_test"],
                                 like["max_iter"], like["enforce_limits"]))
    return out


def shifted_jobs(cfg: dict[str, Any]) -> list:
    """(scenario, method, params, system, None, None) for every configured arm x family x
    system x method (default parameters, overridden by ``[comparison.params]``)."""
    sh = cfg["shifted"]
    specs = method_specs(sh, cfg["comparison"].get("params", {}))
    jobs = []
    for arm in sh["arms"]:
        for family in sh["arm"][arm]["families"]:
            for sc in family_scenarios(cfg, arm, family):
                for system in sh["arm"][arm]["systems"]:
                    for name, params in specs:
                        if system in methods.entry(name).systems:
                            jobs.append((sc, name, params, system, None, None))
    return jobs


def run_shifted(cfg: dict[str, Any], log: Callable[[str], None] | None = None) -> pd.DataFrame:
    """The run rows of every family (the family is the row's ``split`` and ``family``)."""
    for name in cfg["shifted"]["methods"]:
        methods.entry(name)
    from study.progress import Progress

    jobs = shifted_jobs(cfg)
    bar = Progress("shifted families", len(jobs), "runs", enabled=log is not None)
    runs = run_runs(jobs, dict(cfg["unknown"]), int(cfg["suite"]["deviation_samples"]),
                    lambda _i: bar.step())
    bar.close()
    runs.insert(2, "family", runs["split"])
    return runs


def shifted_table(runs: pd.DataFrame, reference: str = REFERENCE) -> pd.DataFrame:
    """One row per (arm, family, system, label): scenarios, tol, success rate, median and p90
    of joint / Jacobian updates, observations, segment deviation [m] and overshoot [m], the
    converged runs that overshoot by more than tol, and against ``reference`` on the same
    scenarios: its success rate, median and p90 deviation, and whether success >= its and
    median deviation <= its."""
    rows = []
    for key, d in runs.groupby(KEYS, sort=True):
        row = dict(zip(KEYS, key), scenarios=len(d), tol_m=float(d.tol_m.iloc[0]),
                   success_rate=float(d.success.astype(bool).mean()))
        for col, stem in (("joint_updates", "joint_updates"), ("jacobian_updates", "jacobian_updates"),
                          ("observations", "observations"), ("deviation_m", "deviation"),
                          ("overshoot_m", "overshoot")):
            unit = "_m" if col.endswith("_m") else ""
            row[f"{stem}_median{unit}"] = float(d[col].median())
            row[f"{stem}_p90{unit}"] = float(np.quantile(d[col].to_numpy(float), 0.9))
        ok = d.success.astype(bool)
        row["converged_overshooting"] = int((ok & (d.overshoot_m > d.tol_m)).sum())
        rows.append(row)
    tab = pd.DataFrame(rows)
    ref = tab[tab.label == reference].set_index(["arm", "family", "system"])
    for c in ("success_rate", "deviation_median_m", "deviation_p90_m"):
        tab[f"ref_{c}"] = [ref[c].get((r.arm, r.family, r.system), np.nan) for r in tab.itertuples()]
    tab["success_ge_ref"] = tab.success_rate >= tab.ref_success_rate
    tab["median_deviation_le_ref"] = tab.deviation_median_m <= tab.ref_deviation_median_m * (1 + 1e-9)
    tab["p90_deviation_le_ref"] = tab.deviation_p90_m <= tab.ref_deviation_p90_m * (1 + 1e-9)
    return tab


def section(tab: pd.DataFrame, method: str, source: str, linked: bool = True) -> str:
    """The index section (Markdown): ``method`` against the reference in every family.
    ``source``: the committed table, a link relative to the index when ``linked``, else a path
    in the repository named as such (an index written elsewhere links only its own files)."""
    where = (f"[{source}]({source})" if linked
             else f"`{source}` in the repository (the committed run, not written by this run)")
    lines = ["## Shifted scenario families (evaluation seeds, fresh draws)", "",
             f"Each family moves one thing of the suite's generator (`study/suites/shifted.py`); "
             f"{int(tab.scenarios.max()) if len(tab) else 0} scenarios per family, success and "
             "segment deviation (median / p90, failures included) against `newton-adaptive` on the "
             f"same scenarios. Table: {where}.", "",
             "| arm | family | system | tol | method | success | ref. success | joint upd. (median) "
             "| Jacobian upd. (median) | obs. (median) | deviation median / p90 | ref. median / p90 "
             "| converged past target |",
             "|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in tab[tab.label == method].itertuples():
        lines.append(
            f"| {r.arm} | {r.family} | {r.system} | {r.tol_m:g} | {r.label} | "
            f"{r.success_rate * 100:.0f} % | {r.ref_success_rate * 100:.0f} % | "
            f"{r.joint_updates_median:g} | {r.jacobian_updates_median:g} | {r.observations_median:g} | "
            f"{r.deviation_median_m * 1e3:.1f} / {r.deviation_p90_m * 1e3:.1f} mm | "
            f"{r.ref_deviation_median_m * 1e3:.1f} / {r.ref_deviation_p90_m * 1e3:.1f} mm | "
            f"{r.converged_overshooting} |")
    sub = tab[(tab.label == method)]
    if len(sub):
        both = sub.success_ge_ref & sub.median_deviation_le_ref
        lines += ["", f"`{method}`: success >= `newton-adaptive`'s and median deviation <= its in "
                  f"{int(both.sum())} of {len(sub)} cells.", ""]
    return "\n".join(lines)


def write_shifted(cfg: dict[str, Any], out: Path, log=None) -> tuple[list[Path], pd.DataFrame]:
    """Run every family, write ``out/shifted_runs.csv``, ``out/shifted.csv`` and ``.md``."""
    from study.report import write_table

    out.mkdir(parents=True, exist_ok=True)
    runs = run_shifted(cfg, log=log)
    runs.to_csv(out / "shifted_runs.csv", index=False)
    tab = shifted_table(runs)
    files = [out / "shifted_runs.csv"]
    files += write_table(tab, out, "shifted", "Shifted scenario families against newton-adaptive")
    return files, tab


def read_committed(cfg: dict[str, Any], root: Path | None = None) -> pd.DataFrame | None:
    """The committed family table (``[shifted].committed``, relative to the repository), or
    None when it has not been generated."""
    root = REPO if root is None else root
    p = root / cfg["shifted"]["committed"]
    return pd.read_csv(p) if p.is_file() else None


def main(argv: list[str] | None = None) -> int:
    from study.config import ConfigError, load_config

    p = argparse.ArgumentParser(prog="python -m study.suites.shifted",
                                description="run the shifted scenario families and write their table")
    p.add_argument("--config", help="TOML overriding study/default.toml (e.g. study/shifted.toml)")
    p.add_argument("--out", default="reports/suite_shifted", help="output folder")
    args = p.parse_args(argv)
    try:
        cfg = load_config(args.config)
        t = time.perf_counter()
        files, tab = write_shifted(cfg, Path(args.out), log=print)
    except (ConfigError, methods.MethodError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    text = section(tab, cfg["suite"]["goal_method"], f"{Path(args.out).name}/shifted.md")
    (Path(args.out) / "section.md").write_text(text + "\n")
    print(text)
    print(f"wrote {len(files) + 1} files to {args.out}/ in {time.perf_counter() - t:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
