"""``python -m study bench``: median time per solve against the Robotics Toolbox ``ik_LM``.

For each arm, every method solves the same position targets (FK of configurations drawn
uniformly within the joint limits) from the same starts, with the same restart policy, as in
:mod:`study.sweep` (which it runs, in one process by default so the timings are not
disturbed by other workers).  It prints, per arm and method, the success rate (the study's
check: independent FK error < tol, q within the limits), the median and p95 time per solve
(wall time around ``solve``, summed over restarts, failures included) and the ratio of the
median to ``rtb-lm``'s median in the same run.  It prints figures; it asserts nothing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import pandas as pd

import methods
import models

from .sweep import (
    DEFAULT_MAX_ITER, DEFAULT_RESTARTS, SweepError, _nonnegative_int, _positive_float, _positive_int,
    run_sweep,
)

REFERENCE = "rtb-lm"
#: methods benchmarked by default: the fast position solvers and the peers.  ``rtb-lm``
#: restarts through the study (same seeded starts as everyone); ``rtb-lm:slimit=100`` is
#: ik_LM as users call it, with its own restarts.
DEFAULT_METHODS = "newton-const:h=1,lm,lm:w=0.1,qp-osqp:h=1:dq_max=0.5,pink,rtb-lm,rtb-lm:slimit=100"


def bench(arms: list[str], targets: int = 50, seed: int = 0, method_specs: list[str] | None = None,
          restarts: int = DEFAULT_RESTARTS, max_iter: int = DEFAULT_MAX_ITER, tol: float = 1e-4,
          jobs: int = 1,
          out: str | Path | None = None, progress: bool = False) -> pd.DataFrame:
    """One row per (arm, method): success rate, median / p95 time per solve, ratio to rtb-lm."""
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(out) if out else Path(tmp)
        for arm in arms:
            rows = run_sweep(arm, "position", targets, seed, method_specs, base / f"bench_{arm}",
                             restarts=restarts, max_iter=max_iter, tol=tol, jobs=jobs,
                             progress=progress, figures=out is not None)
            med = rows.groupby("method", sort=False)["wall_time_s"].median()
            ref = med.get(REFERENCE, float("nan"))
            for m, g in rows.groupby("method", sort=False):
                lines.append({
                    "arm": arm, "method": m, "targets": len(g),
                    "success_rate": float(g["success"].mean()),
                    "median_ms": 1e3 * float(med[m]),
                    "p95_ms": 1e3 * float(g["wall_time_s"].quantile(0.95)),
                    "ratio_to_rtb_lm": float(med[m] / ref) if ref == ref else float("nan"),
                    "median_joint_updates": float(g["joint_updates"].median()),
                })
    return pd.DataFrame(lines)


def format_table(df: pd.DataFrame) -> str:
    head = (f"{'arm':8s} {'method':28s} {'success':>8s} {'median ms':>10s} {'p95 ms':>9s} "
            f"{'x rtb-lm':>9s} {'med. updates':>12s}")
    out = [head, "-" * len(head)]
    for _, r in df.iterrows():
        out.append(f"{r['arm']:8s} {r['method']:28s} {100 * r['success_rate']:7.1f}% "
                   f"{r['median_ms']:10.3f} {r['p95_ms']:9.3f} {r['ratio_to_rtb_lm']:9.2f} "
                   f"{r['median_joint_updates']:12g}")
    return "\n".join(out)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arms", default="panda", help="comma-separated catalog names or URDF paths")
    p.add_argument("--targets", type=_positive_int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default=DEFAULT_METHODS,
                   help=f"comma-separated method specs name[:param=value...] (default: "
                        f"{DEFAULT_METHODS}; 'all' for every available method)")
    p.add_argument("--restarts", type=_nonnegative_int, default=DEFAULT_RESTARTS,
                   help=f"random restarts after a failed attempt (default {DEFAULT_RESTARTS})")
    p.add_argument("--max-iter", type=_positive_int, default=DEFAULT_MAX_ITER,
                   help=f"joint-update cap per attempt (default {DEFAULT_MAX_ITER})")
    p.add_argument("--tol", type=_positive_float, default=1e-4)
    p.add_argument("--jobs", type=_positive_int, default=1,
                   help="worker processes (default 1: undisturbed timings)")
    p.add_argument("--out", default=None, help="keep each arm's sweep files here")


def main(args: argparse.Namespace) -> int:
    arms = [a for a in args.arms.split(",") if a]
    specs = None if args.methods == "all" else [m for m in args.methods.split(",") if m]
    if REFERENCE not in methods.available():
        print(f"note: {REFERENCE} is unavailable ({methods.unavailable().get(REFERENCE)}); "
              "ratios are nan", file=sys.stderr)
    elif specs is not None and REFERENCE not in specs:
        specs.append(REFERENCE)
    try:
        df = bench(arms, args.targets, args.seed, specs, args.restarts, args.max_iter, args.tol,
                   args.jobs, args.out, progress=True)
    except (SweepError, models.ModelError, methods.MethodError) as exc:
        print(f"python -m study bench: error: {exc}", file=sys.stderr)
        return 2
    print(f"{args.targets} position targets per arm within joint limits, seed {args.seed}, "
          f"{args.restarts} restart(s) of <= {args.max_iter} joint updates, tol {args.tol:g} m; "
          "time per solve summed over restarts, failures included")
    print(format_table(df))
    return 0
