"""``python -m study bench --batch``: throughput on many targets, one process, ratios in one run.

Rows, each solving the same N targets (forward kinematics of configurations drawn within the
limits, :func:`study.sweep.target_configuration`) from the same first starts
(:func:`study.sweep.start_configuration`), with ``restarts`` restarts of ``max_iter`` updates:

- ``ik_LM loop``: the Robotics Toolbox's C++ ``ik_LM`` called once per target in a Python loop
  (as the bench's ``ik_LM`` row, :func:`study.bench.reference._ik_lm`);
- ``solve loop``: :func:`methods.solve` once per target, ``seed=row_seed(seed, i)``;
- ``solve_many/1``, ``solve_many/2``: one :func:`methods.solve_many` call on 1 and on 2
  threads (a row for 2 only where numba has 2 threads).

The clock is around the whole pass over the N targets (the loop rows: the loop itself and the
calls; nothing of the study's inside).  Each row makes ``repeats`` passes, the passes of all
rows interleaved in a fresh seeded random order per repeat (a slow spell of the machine falls
on every row alike); a row's time is the median over its passes.  Throughput = N / time;
ratio = a row's throughput over the ``ik_LM loop``'s in the same run.  Success: the study's own
check (:func:`study.sweep.judge`, a fresh load of the arm) of every returned q, over all
passes.  It prints figures; it asserts nothing.
"""

from __future__ import annotations

import gc
import sys
import time
from typing import Any, Callable

import numpy as np
import pandas as pd

import methods
import models

from ..sweep import SweepConfig, judge, seed_c_rand, start_configuration, target_configuration

REFERENCE = "ik_LM loop"
BATCH_TARGETS = 10_000


def bench_batch(arm_name: str = "panda", task: str = "position", targets: int = BATCH_TARGETS,
                repeats: int = 3, seed: int = 0, restarts: int = 20, max_iter: int = 30,
                tol: float = 1e-4, rot_tol: float = 1e-3) -> pd.DataFrame:
    """The rows of the module docstring for one (arm, task): throughput [targets/s], time per
    target [us], success and the ratio to the ik_LM loop."""
    from methods.batch import _threads, row_seeds

    from .reference import _ik_lm

    arm = models.load_arm(arm_name)
    cfg = SweepConfig(arm=arm_name, task=task, seed=seed, tol=tol, rot_tol=rot_tol,
                      max_iter=max_iter, restarts=restarts)
    judge_arm = cfg.load_arm()
    pose = task == "pose"
    P = np.empty((targets, 3))
    R = np.empty((targets, 3, 3)) if pose else None
    Q0 = np.empty((targets, arm.dof))
    for i in range(targets):
        T = judge_arm.placement(target_configuration(judge_arm, seed, i))
        P[i] = T.translation
        if R is not None:
            R[i] = T.rotation
        Q0[i] = start_configuration(arm, seed, i, 0)
    seeds = row_seeds(seed, targets).tolist()
    kw = dict(tol=tol, rot_tol=rot_tol, restarts=restarts, max_iter=max_iter)
    passes: dict[str, Callable[[], list[np.ndarray]]] = {}
    notes = {}
    try:
        ik, _ = _ik_lm(arm, restarts, max_iter, tol, rot_tol, pose)
        Tep = []
        for i in range(targets):
            M = np.eye(4)
            M[:3, 3] = P[i]
            if R is not None:
                M[:3, :3] = R[i]
            Tep.append(M)
        q0_rtb = [np.ascontiguousarray(q[ik.perm]) for q in Q0]   # type: ignore[attr-defined]

        def ik_loop() -> list[np.ndarray]:
            seed_c_rand(seed, 0, 0)
            sols = [ik(_Case(Tep[i], q0_rtb[i])) for i in range(targets)]
            return [ik.to_user(s) for s in sols]   # type: ignore[attr-defined]

        passes[REFERENCE] = ik_loop
    except (methods.MethodError, ImportError) as exc:
        notes[REFERENCE] = str(exc)
    rows_p = list(P)
    rows_r = [None] * targets if R is None else list(R)
    rows_q = list(Q0)

    def solve_loop() -> list[np.ndarray]:
        solve = methods.solve
        res = [solve(arm, rows_p[i], rotation=rows_r[i], q0=rows_q[i], seed=seeds[i], **kw)
               for i in range(targets)]
        return [r.q for r in res]

    passes["solve loop"] = solve_loop
    for th in (1, 2):
        if th <= _threads(None):
            passes[f"solve_many/{th}"] = (lambda th=th: list(
                methods.solve_many(arm, P, rotations=R, q0=Q0, seed=seed, threads=th, **kw).q))
    labels = list(passes)
    for label in labels:   # warm-up, untimed (compilation, caches)
        if label == REFERENCE:
            ik(_Case(Tep[0], q0_rtb[0]))
        elif label == "solve loop":
            methods.solve(arm, P[0], rotation=None if R is None else R[0], q0=Q0[0], **kw)
        else:   # the whole batch: its forward kinematics compiled or loaded (methods.batch)
            methods.solve_many(arm, P, rotations=R, q0=Q0, **kw)
    times = {label: [] for label in labels}
    ok = {label: [] for label in labels}
    for rep in range(repeats):
        for j in np.random.default_rng([seed, 7, rep]).permutation(len(labels)):
            label = labels[j]
            qs = None      # the last pass's results freed, and the garbage collected, before the
            gc.collect()   # clock starts (not counted in the next row's time, whichever it is)
            t0 = time.perf_counter()
            qs = passes[label]()
            times[label].append(time.perf_counter() - t0)
            ok[label].append(np.mean([judge(judge_arm, qs[i], P[i], None if R is None else R[i], cfg).success
                                      for i in range(targets)]))
    ref = np.median(times[REFERENCE]) if REFERENCE in times else np.nan
    lines = []
    for label in labels:
        t = float(np.median(times[label]))
        lines.append({"arm": arm_name, "task": task, "row": label, "targets": targets, "repeats": repeats,
                      "success_rate": float(np.mean(ok[label])), "us_per_target": 1e6 * t / targets,
                      "targets_per_s": targets / t, "ratio": ref / t})
    for label, why in notes.items():
        print(f"note: {arm_name} {task}: {label} cannot run: {why}", file=sys.stderr)
    return pd.DataFrame(lines)


class _Case:
    """What :func:`study.bench.reference._ik_lm`'s call reads."""

    def __init__(self, Tep: np.ndarray, q0_rtb: np.ndarray):
        self.Tep, self.q0_rtb = Tep, q0_rtb


def format_batch(df: pd.DataFrame) -> str:
    cols = ["arm", "task", "row", "targets", "success_rate", "us_per_target", "targets_per_s", "ratio"]
    return df[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}")


def main_batch(args: Any) -> int:
    """``--batch``: the batch rows on the first arm of ``--arms``, position and pose,
    ``--batch-targets`` targets each."""
    from .reference import machine

    arm = [a for a in args.arms.split(",") if a][0]
    frames = []
    try:
        for task in ("position", "pose"):
            frames.append(bench_batch(arm, task, args.batch_targets, args.repeats, args.seed,
                                      args.restarts, args.max_iter, args.tol, args.rot_tol))
    except (models.ModelError, methods.MethodError) as exc:
        print(f"python -m study bench --batch: error: {exc}", file=sys.stderr)
        return 2
    df = pd.concat(frames, ignore_index=True)
    print(f"machine: {machine()}")
    print(f"{args.batch_targets} targets per task on {arm}, seed {args.seed}, same first start for every "
          f"row; {args.restarts} restarts of <= {args.max_iter} joint updates; tol {args.tol:g} m, rot_tol "
          f"{args.rot_tol:g} rad; median over {args.repeats} interleaved passes; ratio: throughput over "
          f"the ik_LM loop's")
    print(format_batch(df))
    if args.csv:
        df.to_csv(args.csv, index=False)
    return 0
