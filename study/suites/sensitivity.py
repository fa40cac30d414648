"""Rounding sensitivity of suite runs: each run again from a start moved by a rounding-sized
step, and whether its outcome holds.

With :mod:`methods.linalg` the methods' arithmetic is the same on every CPU, so a published
number no longer moves with the machine.  Some runs are chaotic all the same (a long failing
Broyden run, a corridor-qp run ending on a stall test): an equally valid rounding anywhere in
them (another libm, compiler or numpy) would end them elsewhere.  This module measures that:

    q0' = q0 + eps * sign(m - q0),   m = (lower + upper) / 2   (eps = 1e-12 rad by default)

(toward the middle of each joint's range, so a start on a limit stays inside), the same
method, system and target, and compares the rerun with the run.  A run is *sensitive* when the
rerun changes its status or its success, its joint updates by more than
max(``JOINT_SLACK``, ``JOINT_REL`` x updates), or its path deviation by more than ``DEV_REL``
(relative).  :func:`summarize` counts them per (arm, split, system, label): a cell whose
medians rest on sensitive runs is reported as such instead of as a number that moves.

Command line (reruns every row of a suite's runs.csv with the default config; minutes for the
default suite)::

    python -m study.suites.sensitivity reports/suite/runs.csv --out sensitivity.csv
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from . import suite
from study.config import load_config
from study.scenario import arm_named

EPS_RAD = 1e-12
JOINT_SLACK = 2
JOINT_REL = 0.05
DEV_REL = 0.05
KEYS = ["arm", "split", "scenario", "system", "method", "label", "parameter", "value"]
GROUP = ["arm", "split", "system", "label"]


def nudged(sc: suite.SuiteScenario, eps: float = EPS_RAD) -> suite.SuiteScenario:
    """The scenario with q0' = q0 + eps sign(m - q0) (m the middle of each joint's range; a
    joint at the middle moves up)."""
    arm = arm_named(sc.arm)
    q0 = np.array(sc.q0)
    mid = 0.5 * (arm.lower + arm.upper)
    step = np.where(q0 <= mid, eps, -eps)
    return dataclasses.replace(sc, q0=tuple(float(v) for v in q0 + step))


def is_sensitive(run: Any, rerun: Any) -> bool:
    """True when ``rerun`` (a row with status, success, joint_updates, deviation_m) differs
    from ``run`` beyond rounding: status or success changed, joint updates by more than
    max(JOINT_SLACK, JOINT_REL x updates), path deviation by more than DEV_REL relative."""
    if run["status"] != rerun["status"] or bool(run["success"]) != bool(rerun["success"]):
        return True
    ja, jb = int(run["joint_updates"]), int(rerun["joint_updates"])
    if abs(ja - jb) > max(JOINT_SLACK, JOINT_REL * max(ja, jb)):
        return True
    da, db = float(run["deviation_m"]), float(rerun["deviation_m"])
    return abs(da - db) > DEV_REL * max(abs(da), abs(db), 1e-15)


def _params(cfg: dict[str, Any], row: Any) -> dict[str, Any]:
    params = dict(cfg["comparison"].get("params", {}).get(row["method"], {}))
    key = row.get("parameter", "")
    if isinstance(key, str) and key:
        value = row["value"]
        params[key] = float(value) if not isinstance(value, (int, float)) else value
    return params


def rerun(cfg: dict[str, Any], runs: pd.DataFrame, eps: float = EPS_RAD,
          progress: Callable[[int, int], None] | None = None) -> pd.DataFrame:
    """Each row of ``runs`` (suite runs.csv rows) rerun from its nudged start: the keys, the
    run's and the rerun's status, success, joint updates and deviation, and ``sensitive``."""
    unknown, samples = dict(cfg["unknown"]), int(cfg["suite"]["deviation_samples"])
    by_split: dict[tuple[str, str], list[suite.SuiteScenario]] = {}
    out = []
    for i, (_, row) in enumerate(runs.iterrows()):
        key = (row["arm"], row["split"])
        if key not in by_split:
            by_split[key] = suite.scenarios(cfg, *key)
        sc = nudged(by_split[key][int(row["scenario"])], eps)
        again = suite.run_one(sc, row["method"], _params(cfg, row), row["system"], unknown, samples)
        rec = {k: row.get(k, "") for k in KEYS}
        for col in ("status", "success", "joint_updates", "deviation_m"):
            rec[col], rec[f"{col}_rerun"] = row[col], again[col]
        rec["sensitive"] = is_sensitive(row, again)
        out.append(rec)
        if progress:
            progress(i + 1, len(runs))
    return pd.DataFrame(out)


def summarize(sens: pd.DataFrame) -> pd.DataFrame:
    """Per (arm, split, system, label): runs, sensitive runs, success flips, and the success
    rate of the runs and of the reruns."""
    g = sens.groupby(GROUP, sort=True)
    return pd.DataFrame({
        "runs": g.size(),
        "sensitive": g.sensitive.sum().astype(int),
        "success_flips": g.apply(lambda d: int((d.success.astype(bool)
                                                != d.success_rerun.astype(bool)).sum()),
                                 include_groups=False),
        "success_rate": g.success.mean(),
        "success_rate_rerun": g.success_rerun.mean(),
    }).reset_index()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m study.suites.sensitivity",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", type=Path, help="a suite runs.csv (e.g. reports/suite/runs.csv)")
    ap.add_argument("--config", type=Path, default=None, help="the TOML the suite was run with")
    ap.add_argument("--eps", type=float, default=EPS_RAD, help="start nudge [rad] (default 1e-12)")
    ap.add_argument("--out", type=Path, default=None, help="write the per-run table here (CSV)")
    args = ap.parse_args(argv)
    cfg = load_config(args.config) if args.config else load_config()
    runs = pd.read_csv(args.runs, keep_default_na=False)

    def tick(i: int, n: int) -> None:
        if i % 50 == 0 or i == n:
            print(f"[sensitivity] {i}/{n} reruns", file=sys.stderr)

    sens = rerun(cfg, runs, args.eps, tick)
    if args.out:
        sens.to_csv(args.out, index=False)
    print(summarize(sens).to_string(index=False))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
