"""``python -m study bench``: time per solve against raw ``ik_LM``, everyone timed the same way.

Rows.  ``ik_LM`` is the Robotics Toolbox's C++ Levenberg-Marquardt called directly on its ETS
(built as :mod:`methods.peers` builds it, from the arm's URDF), with its own restarts:
``slimit = restarts + 1`` searches of ``ilimit = max_iter`` iterations, Chan damping (k = 1),
``joint_limits=True`` (the toolbox's defaults except the budget, which is ours).  Every other row
is one :func:`methods.solve` call with the same restarts and ``max_iter``.

Tolerance match.  ik_LM stops when E = e' W_e e / 2 < tol_E, e = (position; angle-axis) error.
Position: W_e = diag(1, 1, 1, 0, 0, 0) and tol_E = tol^2 / 2, so E < tol_E is exactly
||e_p|| < tol, our test.  Pose: W_e = diag(1, 1, 1, w, w, w), w = (tol / rot_tol)^2, tol_E =
tol^2 / 2: E < tol_E is the ellipse (||e_p|| / tol)^2 + (||e_w|| / rot_tol)^2 < 1, the largest
one inside our box (||e_p|| < tol and ||e_w|| < rot_tol), so every ik_LM success meets our
tolerances (it is asked slightly more than we are).

One timing boundary.  The clock (``time.perf_counter``) is around the one call per target and
row: restarts inside, nothing of the study's inside (targets, starts and the target matrix are
made before it, the success check after it).  Every row gets the same targets (forward
kinematics of configurations drawn within the limits, :func:`study.sweep.target_configuration`)
and the same first start (:func:`study.sweep.start_configuration`); restarts are each solver's
own (ours: the seeded stream of :mod:`methods.kernel.starts`, seed = target index; ik_LM's:
its unseeded random draws).  Rows are interleaved target by target, in a fresh seeded random
order per target, so slow spells of the machine fall on every row alike and every row follows
every other equally often (a fixed rotation would always put the same row after ik_LM, whose
call evicts the caches: that row measured ~5 us slower); each solver is called once before
timing (compilation, caches).

What is inside each clock.  ``ik_LM``: the Python call ``ets.ik_LM(Tep, q0=...)`` through the
toolbox's binding, its C++ search and restarts, and the solution object it builds (q0 in the
toolbox's joint order, Tep and the mask are made before the clock).  Each ``methods.solve``
row: the whole public call as a user makes it, ``methods.solve(arm, target, rotation=...,
q0=..., method=..., tol=..., rot_tol=..., restarts=..., max_iter=..., seed=...)`` with the
arm as the loaded ``Arm`` and arrays for target, rotation and q0: its input handling, the
solve with its restarts, ``converged`` decided by its check, and the ``IKResult``.  For the
kernel methods that is :func:`methods.solve`'s fast path (see there: one compiled call whose
final check recomputes the kernel's forward kinematics at the returned q; a lazily filled
result; its output buffer from a pool of two, see :func:`methods.kernel.methods.take_buffer`:
here every result is dropped after its check, as ik_LM's solution object is).  The ``/bare``
row: the fast path's output buffer and compiled call alone.  The ``/kept`` row: the public
call of its spec (on a second load of the arm, so with its own fast path), every result kept
to the end (appended to a list after the clock): what a caller that stores its results pays
(its pooled buffers held, each result a compact copy of what it reads).

Input-form rows (``spec/FORM``): the public call of ``spec`` with the target in another form
than the float64 array (and ``rotation=`` array) of the plain row, made before the clock, the
arm's own fast path (a second load of the arm): ``/list`` and ``/tuple`` (the position as a
list or tuple of floats, with ``rotation=`` as the plain row), ``/matrix`` (a 4 x 4
homogeneous matrix), ``/se3`` (a ``pinocchio.SE3``), ``/sm`` (a spatialmath ``SE3``); the last
three are pose forms, and have no row for the position task.

Target sets (``--sets``, each a block of rows; all seeded, the same targets for every row):

- ``random``: forward kinematics of configurations drawn uniformly within the limits
  (:func:`study.sweep.target_configuration`), at ``tol``.
- ``outstretched``: configurations near the workspace boundary: drawn uniformly within the
  limits (stream ``[seed, 3, i, k]``, k = 0, 1, ...) and kept when the end point's distance
  ||g(q) - c|| from the first joint's origin c (``Arm.reach_center``) is >= ``OUTSTRETCHED``
  (0.9) x the arm's attained reach R = max over the joint box of ||g(q) - c||, estimated by
  :func:`attained_reach` (L-BFGS-B from seeded starts; ``Arm.reach`` is only a bound, e.g.
  panda's elbow cannot straighten: R = 0.87 of it).  Rejection sampling: the target
  configurations are uniform within the limits conditioned on the distance.
- ``at-limit``: a configuration drawn within the limits (stream ``[seed, 4, i]``) with one or
  two of its joints (drawn) set exactly to a bound (lower or upper, drawn).
- ``tight``: the ``random`` targets at position tolerance ``TIGHT_TOL`` = 1e-6 m (rot_tol as
  given), for every row: ours and ik_LM's (whose tol_E follows, see above).

The first start is :func:`study.sweep.start_configuration` in every set.  A target that
ik_LM solves and a row misses (in any repeat) is collected by :func:`bench`'s ``misses``
(``--misses FILE`` writes them as JSON: arm, task, set, target, rotation, q0, seed and the
budget: each a reproducer of one ``methods.solve`` call).

Success is judged by the study for every row: :func:`study.sweep.judge` on a fresh load of the
arm (position error < tol, rotation error < rot_tol for pose, q within the limits).

Reported per (arm, task, set, row): success over all repeats; median, p95 and mean time [ms] (the
median over repeats of each repeat's statistic); the ratio of the row's median to ik_LM's
median in the same repeat (median over repeats, and its min-max spread).  It prints figures;
it asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, Callable

import numpy as np
import pandas as pd

import methods
import models
from methods.solve import DEFAULT_METHOD

from .reference import Case, _ik_lm, machine  # noqa: F401  (re-exported)
from ..sweep import SweepConfig, judge, seed_c_rand, start_configuration, target_configuration

REFERENCE = "ik_LM"
#: the rows: methods.solve's default (in every input form), the default before its polish and
#: pose no-progress settings, the other kernel rules, their Python twins and the peers
DEFAULT_METHODS = ",".join([DEFAULT_METHOD, "kernel-lm:w=0.1:clamp=true", "kernel-lm:w=0.1", "kernel-newton",
                            *(f"{DEFAULT_METHOD}/{form}" for form in
                              ("bare", "kept", "list", "tuple", "matrix", "se3", "sm")),
                            "lm:w=0.1", "newton-const:h=1", "rtb-lm", "pink"])
#: input-form rows: suffix -> the tasks it applies to
FORMS = {"list": ("position", "pose"), "tuple": ("position", "pose"), "matrix": ("pose",),
         "se3": ("pose",), "sm": ("pose",)}
DEFAULT_ARMS = "panda,xarm7,ur5,kinova"
DEFAULT_RESTARTS, DEFAULT_MAX_ITER = 20, 30
#: target sets (see the module docstring)
SETS = ("random", "outstretched", "at-limit", "tight")
OUTSTRETCHED = 0.9      # outstretched: ||g(q) - c|| >= OUTSTRETCHED x attained reach
TIGHT_TOL = 1e-6        # tight: position tolerance [m]
MAX_DRAWS = 100_000     # outstretched: draws per target before giving up


class UnknownTargetSet(ValueError):
    """A ``--sets`` name that is not one of :data:`SETS`."""


def parse_sets(text: str | list[str]) -> list[str]:
    """Target-set names from ``text`` (comma-separated, or a list), checked against :data:`SETS`
    before anything runs; raises :class:`UnknownTargetSet`."""
    names = [s.strip() for s in (text.split(",") if isinstance(text, str) else text) if s.strip()]
    if not names:
        raise UnknownTargetSet(f"no target set given; choose from {', '.join(SETS)}")
    bad = [s for s in names if s not in SETS]
    if bad:
        raise UnknownTargetSet(f"unknown target set {', '.join(map(repr, bad))}; choose from "
                               f"{', '.join(SETS)}")
    return list(dict.fromkeys(names))


def attained_reach(arm: models.Arm, seed: int = 0, starts: int = 8) -> float:
    """R = max over lower <= q <= upper of ||g(q) - c|| (c = ``arm.reach_center``), estimated
    by L-BFGS-B on -||g(q) - c||^2 (gradient -2 J(q)' (g(q) - c)) from ``starts`` seeded
    configurations within the limits (stream ``[seed, 5]``); at most ``arm.reach`` (the bound)."""
    from scipy.optimize import minimize

    c = arm.reach_center
    rng = np.random.default_rng([seed, 5])

    def f(q: np.ndarray) -> tuple[float, np.ndarray]:
        d = arm.fk(q, False) - c
        return -float(d @ d), -2.0 * arm.jacobian(q, False).T @ d

    best = 0.0
    for _ in range(starts):
        r = minimize(f, arm.random_configuration(rng), jac=True, method="L-BFGS-B",
                     bounds=list(zip(arm.lower, arm.upper)))
        q = np.clip(r.x, arm.lower, arm.upper)
        best = max(best, float(np.linalg.norm(arm.fk(q, False) - c)))
    return best


def outstretched_configuration(arm: models.Arm, seed: int, i: int, reach: float) -> np.ndarray:
    """Target configuration i of the ``outstretched`` set: the first of the draws within the
    limits (stream ``[seed, 3, i]``) whose end point is >= OUTSTRETCHED x ``reach`` from
    ``arm.reach_center``."""
    rng = np.random.default_rng([seed, 3, i])
    for _ in range(MAX_DRAWS):
        q = arm.random_configuration(rng)
        if np.linalg.norm(arm.fk(q, False) - arm.reach_center) >= OUTSTRETCHED * reach:
            return q
    raise methods.InvalidProblem(f"bench: {arm.name}: no outstretched configuration in {MAX_DRAWS} "
                                 f"draws (reach {reach:g} m)")


def at_limit_configuration(arm: models.Arm, seed: int, i: int) -> np.ndarray:
    """Target configuration i of the ``at-limit`` set: drawn within the limits (stream
    ``[seed, 4, i]``), then one or two drawn joints set to a drawn bound."""
    rng = np.random.default_rng([seed, 4, i])
    q = arm.random_configuration(rng)
    for j in rng.choice(arm.dof, size=int(rng.integers(1, 3)), replace=False):
        q[j] = arm.upper[j] if rng.integers(2) else arm.lower[j]
    return q


def set_configurations(arm: models.Arm, target_set: str, seed: int, targets: int) -> list[np.ndarray]:
    """The target configurations of ``target_set`` (see the module docstring)."""
    if target_set in ("random", "tight"):
        return [target_configuration(arm, seed, i) for i in range(targets)]
    if target_set == "outstretched":
        reach = attained_reach(arm, seed)
        return [outstretched_configuration(arm, seed, i, reach) for i in range(targets)]
    if target_set == "at-limit":
        return [at_limit_configuration(arm, seed, i) for i in range(targets)]
    raise UnknownTargetSet(f"unknown target set {target_set!r}; choose from {', '.join(SETS)}")


def _ours(arm: models.Arm, spec: str, restarts: int, max_iter: int, tol: float,
          rot_tol: float) -> Callable[[Case], Any]:
    def call(case: Case) -> Any:
        return methods.solve(arm, case.target, rotation=case.rotation, q0=case.q0, method=spec,
                             tol=tol, rot_tol=rot_tol, restarts=restarts, max_iter=max_iter,
                             seed=case.seed)

    call.to_user = lambda res: res.q  # type: ignore[attr-defined]
    return call


def _kept(arm: models.Arm, spec: str, restarts: int, max_iter: int, tol: float,
          rot_tol: float) -> Callable[[Case], Any]:
    """``spec/kept``: the ``spec`` row, but every result is kept until the end of the bench
    (a caller that stores its results): the fast path's pooled output buffers are then never
    free.  The call is the ``spec`` row's own (the same public call, no wrapper inside the
    clock); the bench appends each result to ``call.keep`` after the clock.  ``arm`` must be
    another object than the ``spec`` row's (the fast path, and its buffers, are per arm
    object)."""
    ours = _ours(arm, spec, restarts, max_iter, tol, rot_tol)
    ours.keep = []  # type: ignore[attr-defined]
    return ours


def _in_form(case: Case, form: str) -> tuple[Any, np.ndarray | None]:
    """(target, rotation) of ``case`` in input form ``form`` (see the module docstring)."""
    if form in ("list", "tuple"):
        kind = list if form == "list" else tuple
        return kind(case.target.tolist()), case.rotation
    H = np.eye(4)
    H[:3, 3], H[:3, :3] = case.target, case.rotation
    if form == "matrix":
        return H, None
    if form == "se3":
        import pinocchio as pin
        return pin.SE3(case.rotation.copy(), case.target.copy()), None
    import spatialmath
    return spatialmath.SE3(H, check=False), None


def _form(arm: models.Arm, spec: str, form: str, restarts: int, max_iter: int, tol: float,
          rot_tol: float, cases: list[Case]) -> Callable[[Case], Any]:
    """``spec/FORM``: the public call with the target in input form ``form`` (converted here,
    before the clock), on its own arm object."""
    given = {case.seed: _in_form(case, form) for case in cases}

    def call(case: Case) -> Any:
        target, rotation = given[case.seed]
        return methods.solve(arm, target, rotation=rotation, q0=case.q0, method=spec, tol=tol,
                             rot_tol=rot_tol, restarts=restarts, max_iter=max_iter, seed=case.seed)

    call.to_user = lambda res: res.q  # type: ignore[attr-defined]
    return call


def _bare(arm: models.Arm, spec: str, restarts: int, max_iter: int, tol: float, rot_tol: float,
          pose: bool) -> Callable[[Case], Any]:
    """The compiled call of :func:`methods.solve`'s fast path alone (``spec/bare``): its output
    buffer (from the fast path's pool) and :func:`methods.kernel._jit.run`'s compiled entry,
    nothing else (no input checks, no result object) -- what the one-call API adds is the
    difference to the ``spec`` row."""
    from methods.kernel.methods import FastKernel, KernelMethod, take_buffer
    from methods.solve import _method

    m = _method(spec)
    if not isinstance(m, KernelMethod):
        raise methods.InvalidProblem(f"bench row {spec}/bare: {spec} is not a kernel method here")
    fast = FastKernel(m, arm, tol=tol, rot_tol=rot_tol, max_iter=max_iter, restarts=restarts,
                      limits=True, pose=pose)
    run, S, I, size, pool = fast._entry, fast.S, fast.I, fast.size, fast.pool
    n = arm.dof

    def call(case: Case) -> Any:
        buf = take_buffer(pool, size)
        target = case.target if case.rotation is None else np.concatenate((case.target,
                                                                           case.rotation.reshape(9)))
        run(case.q0, target, case.seed, S, I, buf, 0, False, 0)   # one call: no slices
        return buf

    call.to_user = lambda buf: buf[:n]  # type: ignore[attr-defined]
    return call


def bench_arm(arm_name: str, task: str, specs: list[str], targets: int = 100, repeats: int = 3,
              seed: int = 0, restarts: int = DEFAULT_RESTARTS, max_iter: int = DEFAULT_MAX_ITER,
              tol: float = 1e-4, rot_tol: float = 1e-3, target_set: str = "random",
              misses: list[dict[str, Any]] | None = None) -> pd.DataFrame:
    """Rows for one (arm, task, target set): ik_LM (when the toolbox can run) and every spec;
    a target ik_LM solves and a row misses is appended to ``misses`` (when given)."""
    parse_sets([target_set])
    if target_set == "tight":
        tol = TIGHT_TOL
    arm = models.load_arm(arm_name)
    cfg = SweepConfig(arm=arm_name, task=task, seed=seed, tol=tol, rot_tol=rot_tol,
                      max_iter=max_iter, restarts=restarts)
    judge_arm = cfg.load_arm()
    pose = task == "pose"
    cases = []
    for i, q_t in enumerate(set_configurations(judge_arm, target_set, seed, targets)):
        T = judge_arm.placement(q_t)
        Tep = np.eye(4)
        Tep[:3, 3] = T.translation
        if pose:
            Tep[:3, :3] = T.rotation
        cases.append(Case(T.translation.copy(), T.rotation.copy() if pose else None,
                          start_configuration(arm, seed, i, 0), Tep, i))
    rows: dict[str, Callable[[Case], Any]] = {}
    notes = {}
    try:
        rows[REFERENCE], _ = _ik_lm(arm, restarts, max_iter, tol, rot_tol, pose)
        for case in cases:
            case.q0_rtb = np.ascontiguousarray(case.q0[rows[REFERENCE].perm])  # type: ignore[attr-defined]
    except (methods.MethodError, ImportError) as exc:
        notes[REFERENCE] = str(exc)
    for spec in specs:
        if spec.endswith("/bare"):
            rows[spec] = _bare(arm, spec[:-5], restarts, max_iter, tol, rot_tol, pose)
        elif spec.endswith("/kept"):
            rows[spec] = _kept(models.load_arm(arm_name), spec[:-5], restarts, max_iter, tol,
                               rot_tol)
        elif spec.rpartition("/")[2] in FORMS:
            base, _, form = spec.rpartition("/")
            if task in FORMS[form]:
                try:
                    rows[spec] = _form(models.load_arm(arm_name), base, form, restarts, max_iter,
                                       tol, rot_tol, cases)
                except ImportError as exc:   # /sm without spatialmath (it comes with the peers)
                    notes[spec] = f"{exc}; install it with pip install -e '.[peers]'"
        else:
            rows[spec] = _ours(arm, spec, restarts, max_iter, tol, rot_tol)
    labels = list(rows)
    for label in labels:   # warm-up, untimed: compilation, caches, lazy imports
        rows[label](cases[0])
    times = {label: np.empty((repeats, targets)) for label in labels}
    ok = {label: np.zeros((repeats, targets), bool) for label in labels}
    for rep in range(repeats):
        for i, case in enumerate(cases):
            for j in np.random.default_rng([seed, rep, i]).permutation(len(labels)):
                label = labels[j]
                call = rows[label]
                seed_c_rand(seed, i, 0)   # ik_LM's restarts draw from C rand(): same draws each repeat
                t0 = time.perf_counter()
                out = call(case)
                t1 = time.perf_counter()
                times[label][rep, i] = t1 - t0
                keep = getattr(call, "keep", None)
                if keep is not None:   # a /kept row: the result stays alive to the end
                    keep.append(out)
                ok[label][rep, i] = judge(judge_arm, call.to_user(out), case.target,  # type: ignore
                                          case.rotation, cfg).success
    ref = times.get(REFERENCE)
    if misses is not None and ref is not None:
        for label in labels:
            for rep, i in zip(*np.nonzero(ok[REFERENCE] & ~ok[label])):
                c = cases[i]
                misses.append({"arm": arm_name, "task": task, "set": target_set, "row": label,
                               "repeat": int(rep), "index": int(i), "seed": c.seed,
                               "target": c.target.tolist(),
                               "rotation": None if c.rotation is None else c.rotation.tolist(),
                               "q0": c.q0.tolist(), "tol": tol, "rot_tol": rot_tol,
                               "restarts": restarts, "max_iter": max_iter})
    lines = []
    for label in labels:
        t = times[label]
        med = np.median(t, axis=1)
        ratio = med / np.median(ref, axis=1) if ref is not None else np.full(repeats, np.nan)
        lines.append({
            "arm": arm_name, "task": task, "set": target_set, "tol": tol, "row": label,
            "targets": targets, "repeats": repeats,
            "success_rate": float(ok[label].mean()),
            "median_ms": 1e3 * float(np.median(med)),
            "p95_ms": 1e3 * float(np.median(np.percentile(t, 95, axis=1))),
            "mean_ms": 1e3 * float(np.median(t.mean(axis=1))),
            "ratio": float(np.median(ratio)), "ratio_min": float(ratio.min()),
            "ratio_max": float(ratio.max()),
        })
    for label, why in notes.items():
        print(f"note: {arm_name} {task}: {label} cannot run: {why}", file=sys.stderr)
    return pd.DataFrame(lines)


def bench(arms: list[str], specs: list[str] | None = None, pose_arms: list[str] | None = None,
          targets: int = 100, repeats: int = 3, seed: int = 0, restarts: int = DEFAULT_RESTARTS,
          max_iter: int = DEFAULT_MAX_ITER, tol: float = 1e-4, rot_tol: float = 1e-3,
          progress: bool = False, sets: str | list[str] = "random",
          misses: list[dict[str, Any]] | None = None) -> pd.DataFrame:
    """All rows: position on ``arms``, pose on ``pose_arms``, for each target set of ``sets``
    (see the module docstring); ``misses`` as in :func:`bench_arm`."""
    specs = DEFAULT_METHODS.split(",") if specs is None else specs
    names = parse_sets(sets)
    jobs = [(a, "position") for a in arms] + [(a, "pose") for a in (pose_arms or [])]
    frames = []
    for target_set in names:
        for arm, task in jobs:
            if progress:
                print(f"bench: {target_set} {arm} {task} ...", file=sys.stderr, flush=True)
            frames.append(bench_arm(arm, task, specs, targets, repeats, seed, restarts, max_iter,
                                    tol, rot_tol, target_set, misses))
    return pd.concat(frames, ignore_index=True)


def format_table(df: pd.DataFrame) -> str:
    """The bench's table as text, its row column as wide as its longest spec (at least 36)."""
    w = max([36] + [len(str(r)) for r in df["row"]])
    head = (f"{'set':12s} {'arm':8s} {'task':8s} {'row':{w}s} {'success':>8s} {'median ms':>10s} "
            f"{'p95 ms':>8s} {'mean ms':>8s} {'x ik_LM':>8s} {'spread':>12s}")
    out = [head, "-" * len(head)]
    for _, r in df.iterrows():
        out.append(f"{r['set']:12s} {r['arm']:8s} {r['task']:8s} {r['row']:{w}s} "
                   f"{100 * r['success_rate']:7.1f}% {r['median_ms']:10.4f} {r['p95_ms']:8.3f} "
                   f"{r['mean_ms']:8.3f} {r['ratio']:8.3f} "
                   f"{r['ratio_min']:5.3f}-{r['ratio_max']:5.3f}")
    return "\n".join(out)


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def _nonnegative_int(text: str) -> int:
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {v}")
    return v


def _positive_float(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arms", default=DEFAULT_ARMS, help="comma-separated catalog names (position task)")
    p.add_argument("--pose-arms", default="panda",
                   help="comma-separated catalog names (pose task); '' for none")
    p.add_argument("--targets", type=_positive_int, default=100)
    p.add_argument("--repeats", type=_positive_int, default=3, help="passes over the targets (spread)")
    p.add_argument("--seed", type=_nonnegative_int, default=0)
    p.add_argument("--methods", default=DEFAULT_METHODS,
                   help=f"comma-separated specs name[:param=value...] for methods.solve "
                        f"(default: {DEFAULT_METHODS}); a spec ending in '/bare' times the compiled "
                        "kernel call alone, one ending in '/kept' keeps every result, one ending in "
                        f"/{'|/'.join(FORMS)} gives the target in that input form")
    p.add_argument("--restarts", type=_nonnegative_int, default=DEFAULT_RESTARTS)
    p.add_argument("--max-iter", type=_positive_int, default=DEFAULT_MAX_ITER)
    p.add_argument("--tol", type=_positive_float, default=1e-4)
    p.add_argument("--rot-tol", type=_positive_float, default=1e-3)
    p.add_argument("--sets", default="random",
                   help=f"comma-separated target sets, of {','.join(SETS)} (see the module docstring)")
    p.add_argument("--csv", default=None, help="also write the table to this CSV file")
    p.add_argument("--misses", default=None,
                   help="write every target ik_LM solves and a row misses to this JSON file")
    p.add_argument("--batch", action="store_true",
                   help="instead: throughput of the ik_LM loop, the solve loop and solve_many on 1 and 2 "
                        "threads (study/bench/batch.py), on the first of --arms")
    p.add_argument("--batch-targets", type=_positive_int, default=10_000, help="targets of --batch")
    p.add_argument("--startup", action="store_true",
                   help="instead: the time of a new process to its first solved target "
                        "(study/bench/startup.py), on the first of --arms")
    p.add_argument("--startup-runs", type=_positive_int, default=5, help="processes per row of --startup")


class BenchError(ValueError):
    """Bad bench arguments (no arm, no method, an output file that cannot be written)."""


def check_outputs(*paths: str | None) -> None:
    """Each output file's folder exists and the path is not a folder, checked before the bench
    runs (minutes), so that its table is never lost at the end."""
    from pathlib import Path

    for path in paths:
        if path is None:
            continue
        p = Path(path)
        if p.is_dir():
            raise BenchError(f"{p} is a folder; give a file name")
        folder = p.parent if str(p.parent) else Path(".")
        if not folder.is_dir():
            raise BenchError(f"{p}: the folder {folder} does not exist; create it first")
        if not os.access(folder, os.W_OK):
            raise BenchError(f"{p}: the folder {folder} is not writable")


def main(args: argparse.Namespace) -> int:
    if getattr(args, "batch", False):
        from .batch import main_batch
        return main_batch(args)
    if getattr(args, "startup", False):
        from .startup import main_startup
        return main_startup(args)
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    pose_arms = [a.strip() for a in args.pose_arms.split(",") if a.strip()]
    specs = [m.strip() for m in args.methods.split(",") if m.strip()]
    misses: list[dict[str, Any]] = []
    try:
        if not arms and not pose_arms:
            raise BenchError(f"--arms {args.arms!r} and --pose-arms {args.pose_arms!r} name no "
                             f"arm; catalog arms: {', '.join(sorted(models.CATALOG))}")
        for a in arms + pose_arms:
            if a not in models.CATALOG:
                raise BenchError(f"--arms / --pose-arms: {a!r} is not a catalog arm "
                                 f"({', '.join(sorted(models.CATALOG))})")
        if not specs:
            raise BenchError(f"--methods {args.methods!r} names no method")
        check_outputs(args.csv, args.misses)
        sets = parse_sets(args.sets)
        df = bench(arms, specs, pose_arms, args.targets, args.repeats, args.seed, args.restarts,
                   args.max_iter, args.tol, args.rot_tol, progress=True, sets=sets, misses=misses)
    except (models.ModelError, methods.MethodError, UnknownTargetSet, BenchError) as exc:
        print(f"python -m study bench: error: {exc}", file=sys.stderr)
        return 2
    print(f"machine: {machine()}")
    print(f"{args.targets} targets per arm, task and set (sets: {', '.join(sets)}), seed {args.seed}, "
          f"same first start for every row; {args.restarts} restarts of <= {args.max_iter} joint updates "
          f"inside one call per target; tol {args.tol:g} m (tight: {TIGHT_TOL:g} m), rot_tol "
          f"{args.rot_tol:g} rad; {args.repeats} repeats (spread: min-max of the per-repeat ratio)")
    print(format_table(df))
    if misses:
        counts = pd.DataFrame(misses).groupby(["set", "arm", "task", "row"]).size()
        print("targets ik_LM solves and the row misses (target x repeat):")
        print(counts.to_string())
    if args.csv:
        df.to_csv(args.csv, index=False)
    if args.misses:
        import json
        with open(args.misses, "w") as fh:
            json.dump(misses, fh, indent=1)
    return 0
