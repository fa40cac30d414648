"""Random-target sweep of methods on one arm: ``python -m study sweep --arm panda``.

Targets are the forward kinematics of configurations drawn uniformly within the joint limits;
starts are drawn the same way.  Target ``i`` and its ``k``-th start come from their own
seeded generators (``numpy.random.default_rng([seed, 0, i])`` and ``[seed, 1, i, k]``), so
every method gets the same targets and starts, whatever the order, the worker or the number
of targets.

Restart policy: a method gets attempt ``k = 0`` from start 0; while the study's check fails
and ``k < restarts`` it gets another attempt from start ``k + 1``.  Counts and wall time add
up over the attempts.

Success is judged by the study, not the method: an independent forward-kinematics call (a
fresh load of the arm, not the one the method used) on the returned q gives the position
error (< ``tol`` [m]) and, for the pose task, the orientation error ||log(R_d R(q)^T)||
(< ``rot_tol`` [rad]); q must be within the joint limits (1e-9 slack).  An attempt that raises
a method error ends the row with status ``error``: the row's q is that attempt's start and
nothing is judged (errors and limit violation NaN, the limit check empty: not applicable, so
``summary.csv`` counts the row under ``errors``, never under ``limit_violations``).

Execution (:mod:`study.engine`): ``jobs=1`` runs in this process; ``jobs=N`` on a Dask
``LocalCluster`` of N worker processes; ``scheduler=ADDRESS`` on a running Dask cluster.  The
rows are the same whatever the execution, apart from ``wall_time_s``.

Output (``out``): ``sweep.sqlite``, the store (:mod:`study.engine.store`): one row per (arm, task,
method, target), written one transaction per chunk as chunks complete, with the code version
and the sweep's arguments; a rerun with the same arguments computes only the rows it lacks
(``resuming: N of M done``), and refuses a store written by another code version unless
``fresh``.  Exported from it: ``sweep.json`` (arguments and code version), ``sweep.csv``
(rows in key order: method as listed, then target), ``summary.csv``, ``summary.md`` and
figures ``success_vs_budget.png`` and ``wall_time.png`` (once every row is present).
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd
import pinocchio as pin

import methods
from methods import linalg
import models

from study import engine
from study.engine import EngineError
from study.engine.store import Store, StoreError, StoreFull, StoreUnwritable, write_csv
from .report import plot, summarize, summary_markdown
from .spec import (  # noqa: F401  (the sweep's public names)
    CALL_SYSTEM, DEFAULT_MAX_ITER, DEFAULT_RESTARTS, MANY_CALL, ONE_CALL, TASKS, ManyCall, MethodSpec,
    OneCall, SweepConfig, SweepError,
)

COUNT_FIELDS = ("joint_updates", "jacobian_updates", "observations", "secant_updates",
                "solver_calls", "solver_iterations")
COLUMNS = (["arm", "task", "method", "target", "attempts", "success", "status",
            "pos_error", "rot_error", "within_limits", "limit_violation"]
           + list(COUNT_FIELDS)
           + ["wall_time_s", "target_x", "target_y", "target_z", "q", "message"])
#: the store's key columns, in key order
KEY = ("arm", "task", "method", "target")
#: columns that differ between executions of the same sweep (everything else is identical)
TIMING_COLUMNS = ("wall_time_s",)
LIMIT_SLACK = 1e-9
STORE = "sweep.sqlite"
#: slow imports of the peers, done once in the local workers' fork server (see study.engine)
PRELOAD = {"rtb-lm": ("roboticstoolbox", "roboticstoolbox.models.URDF.URDFRobot", "xacrodoc"),
           "pink": ("pink", "qpsolvers", "daqp")}
#: the files a sweep writes into its folder (``fresh`` removes exactly these)
OUTPUTS = (STORE, "sweep.json", "sweep.csv", "summary.csv", "summary.md",
           "success_vs_budget.png", "wall_time.png")

def target_configuration(arm: models.Arm, seed: int, i: int) -> np.ndarray:
    return arm.random_configuration(np.random.default_rng([seed, 0, i]))


def start_configuration(arm: models.Arm, seed: int, i: int, attempt: int) -> np.ndarray:
    return arm.random_configuration(np.random.default_rng([seed, 1, i, attempt]))


@dataclass
class Judgement:
    success: bool
    pos_error: float
    rot_error: float
    within_limits: bool | None  # None: not applicable (no q was returned: an error row)
    limit_violation: float


#: The verdict of an attempt that raised: nothing returned, so nothing judged.  Its limit
#: check is not applicable (empty in sweep.csv), not a violation; the row counts under errors.
NOT_JUDGED = Judgement(False, float("nan"), float("nan"), None, float("nan"))


def judge(arm: models.Arm, q: np.ndarray, target: np.ndarray, R_target: np.ndarray | None,
          cfg: SweepConfig) -> Judgement:
    """The study's own success check on the returned q (see module docstring)."""
    q = np.asarray(q, float)
    if q.shape != (arm.dof,) or not np.all(np.isfinite(q)):
        return Judgement(False, np.inf, np.inf, False, np.inf)
    T = arm.placement(q)
    pos = linalg.norm(T.translation - target)
    rot = linalg.norm(pin.log3(linalg.matmul(R_target, T.rotation.T))) if R_target is not None else 0.0
    violation = float(max(0.0, np.max(arm.lower - q), np.max(q - arm.upper)))
    within = violation <= LIMIT_SLACK
    ok = pos < cfg.tol and within and (R_target is None or rot < cfg.rot_tol)
    return Judgement(bool(ok), pos, rot, bool(within), violation)



# ----------------------------------------------------------------------------- worker
@dataclass
class _Context:
    """What a worker builds once per sweep configuration and keeps between chunks."""

    cfg: SweepConfig
    arm: models.Arm
    judge_arm: models.Arm
    system: Any
    solvers: dict[str, Any] = field(default_factory=dict)

    def solver(self, spec: MethodSpec) -> Any:
        if spec.label not in self.solvers:
            solver = self.solvers[spec.label] = spec.make()
            if hasattr(solver, "check_arm"):  # peers build their own model of the arm here
                solver.check_arm(self.arm)
        return self.solvers[spec.label]


@dataclass(frozen=True)
class SweepWorkload:
    """The sweep as an :mod:`study.engine` workload: a job is ``(method label, target i)``.

    The worker cache is keyed by the configuration, so a worker keeps its arms, system and
    solvers for every chunk of the sweep, and across sweeps of the same configuration."""

    cfg: SweepConfig
    specs: tuple[MethodSpec, ...]

    def cache_key(self) -> tuple[str, SweepConfig]:
        return ("sweep", self.cfg)

    def setup(self) -> _Context:
        arm = self.cfg.load_arm()
        ctx = _Context(self.cfg, arm, self.cfg.load_arm(), methods.make_system(arm, self.cfg.system))
        for spec in self.specs:
            ctx.solver(spec)
            warm_up(self.cfg, spec)
        return ctx

    def _spec(self, label: str) -> MethodSpec:
        return next(s for s in self.specs if s.label == label)

    def run(self, ctx: _Context, job: tuple[str, int]) -> dict[str, Any]:
        label, i = job
        return solve_target(ctx, self._spec(label), int(i))

    def run_batch(self, ctx: _Context, jobs: Sequence[tuple[str, int]]) -> list[dict[str, Any]]:
        """A chunk's rows in job order: the ``/many`` specs' targets solved together
        (:func:`solve_targets_together`), every other job one at a time (:meth:`run`)."""
        rows: list[Any] = [None] * len(jobs)
        together: dict[str, list[tuple[int, int]]] = {}
        for j, (label, i) in enumerate(jobs):
            if self._spec(label).form == "many":
                together.setdefault(label, []).append((j, int(i)))
            else:
                rows[j] = self.run(ctx, (label, i))
        for label, members in together.items():
            batch = solve_targets_together(ctx, self._spec(label), [i for _, i in members])
            for (j, _), row in zip(members, batch):
                rows[j] = row
        return rows


#: joint updates of the warm-up solve (enough to run every code path of one update)
WARM_UP_ITER = 3


def warm_up(cfg: SweepConfig, spec: MethodSpec) -> None:
    """One untimed solve of a throwaway problem (from a generator the targets and starts never
    use) by a fresh solver on a fresh arm and system, so that what the first call of a method
    costs once per process (a compile, a cache load, a solver build) is not counted in the
    first target's time; nothing it touches is used by the rows."""
    arm = cfg.load_arm()
    rng = np.random.default_rng([cfg.seed, 2])
    q0, q_t = arm.random_configuration(rng), arm.random_configuration(rng)
    T = arm.placement(q_t)
    problem = methods.Problem(q0, T.translation.copy(), tol=cfg.tol, max_iter=WARM_UP_ITER,
                              enforce_limits=True, rot_tol=cfg.rot_tol,
                              target_rotation=T.rotation.copy() if cfg.task == "pose" else None)
    try:
        solver = spec.make()
        if hasattr(solver, "check_arm"):
            solver.check_arm(arm)
        solver.solve(problem, methods.make_system(arm, cfg.system), cfg.task)
    except methods.MethodError:  # the rows meet (and report) it on their own
        pass


def _c_srand() -> Any:
    try:
        return ctypes.CDLL(None).srand
    except (OSError, AttributeError):  # no C library to seed here: nothing to do
        return None


_SRAND = _c_srand()


def seed_c_rand(seed: int, i: int, attempt: int) -> None:
    """Seed the C library's ``rand()`` for attempt ``attempt`` on target ``i``.

    The Robotics Toolbox's C++ ``ik_LM`` draws from ``rand()`` (its restarts, and with
    ``joint_limits`` on a failed search); unseeded, two runs of the same sweep then differ on
    its failed rows, whatever the execution.  Seeded per attempt, a row depends on its job
    only, in any process (the generator is per process: workers run one thread each).
    """
    if _SRAND is not None:
        _SRAND(int(np.random.SeedSequence([seed, 2, i, attempt]).generate_state(1)[0]))


def solve_target(ctx: _Context, spec: MethodSpec, i: int) -> dict[str, Any]:
    """One row: method ``spec`` on target ``i``, with the restart policy."""
    cfg, arm = ctx.cfg, ctx.arm
    method = ctx.solver(spec)
    q_t = target_configuration(arm, cfg.seed, i)
    T_t = ctx.judge_arm.placement(q_t)
    target = T_t.translation.copy()
    R_t = T_t.rotation.copy() if cfg.task == "pose" else None
    totals = dict.fromkeys(COUNT_FIELDS, 0)
    wall = 0.0
    status, message, q = "error", "", start_configuration(arm, cfg.seed, i, 0)
    verdict = NOT_JUDGED
    attempts = 0
    for k in range(cfg.restarts + 1):
        q0 = start_configuration(arm, cfg.seed, i, k)
        problem = methods.Problem(q0, target, tol=cfg.tol, max_iter=cfg.max_iter,
                                  enforce_limits=True, target_rotation=R_t, rot_tol=cfg.rot_tol)
        attempts += 1
        seed_c_rand(cfg.seed, i, k)
        t0 = time.perf_counter()
        try:
            res = method.solve(problem, ctx.system, cfg.task)
        except methods.MethodError as exc:  # a method-level failure on this target: a row
            wall += time.perf_counter() - t0
            # the row reports this attempt: its status, its start, no verdict (not an
            # earlier attempt's)
            status, message, q, verdict = "error", f"{type(exc).__name__}: {exc}", q0, NOT_JUDGED
            break
        wall += time.perf_counter() - t0
        for f in COUNT_FIELDS:
            totals[f] += int(getattr(res.counts, f))
        status, message, q = str(res.status), res.message, res.q
        verdict = judge(ctx.judge_arm, q, target, R_t, cfg)
        if verdict.success:
            break
    return _row(arm, cfg, spec, i, attempts, verdict, status, totals, wall, target, q, message)


def _row(arm: models.Arm, cfg: SweepConfig, spec: MethodSpec, i: int, attempts: int,
         verdict: Judgement, status: str, totals: dict[str, int], wall: float, target: np.ndarray,
         q: np.ndarray, message: str) -> dict[str, Any]:
    return {
        "arm": arm.name, "task": cfg.task, "method": spec.label, "target": i,
        "attempts": attempts, "success": verdict.success, "status": status,
        "pos_error": verdict.pos_error, "rot_error": verdict.rot_error,
        "within_limits": verdict.within_limits, "limit_violation": verdict.limit_violation,
        **totals, "wall_time_s": wall,
        "target_x": float(target[0]), "target_y": float(target[1]), "target_z": float(target[2]),
        "q": " ".join(repr(float(x)) for x in np.asarray(q, float)),
        "message": message.replace("\n", " ")[:300],
    }


#: BatchResult's count arrays -> the sweep's count columns (the kernel methods count no
#: secant updates, solver calls or solver iterations)
_BATCH_COUNTS = ("joint_updates", "jacobian_updates", "observations")


def _batch_message(status: str, max_iter: int) -> str:
    """The message ``methods.solve`` gives a one-attempt kernel result of this status."""
    from methods.kernel.methods import STATUS_MESSAGES, STATUSES

    for code, st in enumerate(STATUSES):
        if str(st) == status:
            return STATUS_MESSAGES[code].format(max_iter=max_iter)
    return status.replace("_", " ")


def solve_targets_together(ctx: _Context, spec: MethodSpec, targets: Sequence[int]) -> list[dict[str, Any]]:
    """The rows of a ``/many`` spec (:class:`ManyCall`) on targets ``targets``, with the
    restart policy of :func:`solve_target`: attempt k is one ``methods.solve_many`` call over
    the rows not yet judged a success, from their k-th starts.  Each row equals the ``/solve``
    row of the same method (same q, status, counts and verdict); its wall time is its share
    of the calls it took part in (each call's time split evenly over its rows).  A method
    error of a call ends every row of that call with status ``error``, as in
    :func:`solve_target`."""
    cfg, arm = ctx.cfg, ctx.arm
    caller = ctx.solver(spec)
    N = len(targets)
    frames = [ctx.judge_arm.placement(target_configuration(arm, cfg.seed, i)) for i in targets]
    P = np.array([T.translation for T in frames]).reshape(N, 3)
    R = np.array([T.rotation for T in frames]).reshape(N, 3, 3) if cfg.task == "pose" else None
    totals = [dict.fromkeys(COUNT_FIELDS, 0) for _ in range(N)]
    wall, attempts = [0.0] * N, [0] * N
    status, message = ["error"] * N, [""] * N
    q = [start_configuration(arm, cfg.seed, i, 0) for i in targets]
    verdict = [NOT_JUDGED] * N
    pending = list(range(N))
    for k in range(cfg.restarts + 1):
        if not pending:
            break
        starts = np.array([start_configuration(arm, cfg.seed, targets[r], k) for r in pending])
        t0 = time.perf_counter()
        try:
            res = caller.solve_rows(P[pending], None if R is None else R[pending], starts, cfg.tol,
                                    cfg.rot_tol, cfg.max_iter)
        except methods.MethodError as exc:   # every row of this call ends here
            share = (time.perf_counter() - t0) / len(pending)
            for j, r in enumerate(pending):
                attempts[r] += 1
                wall[r] += share
                status[r], message[r], q[r] = "error", f"{type(exc).__name__}: {exc}", starts[j]
                verdict[r] = NOT_JUDGED
            break
        share = (time.perf_counter() - t0) / len(pending)
        still = []
        for j, r in enumerate(pending):
            attempts[r] += 1
            wall[r] += share
            for f in _BATCH_COUNTS:
                totals[r][f] += int(getattr(res, f)[j])
            status[r], q[r] = str(res.status[j]), res.q[j]
            message[r] = _batch_message(str(res.status[j]), cfg.max_iter)
            verdict[r] = judge(ctx.judge_arm, q[r], P[r], None if R is None else R[r], cfg)
            if not verdict[r].success:
                still.append(r)
        pending = still
    return [_row(arm, cfg, spec, i, attempts[r], verdict[r], status[r], totals[r], wall[r], P[r], q[r],
                 message[r]) for r, i in enumerate(targets)]


# ----------------------------------------------------------------------------- files
def read_rows(path: str | Path) -> pd.DataFrame:
    """The rows of an exported ``sweep.csv``, typed; a malformed file raises
    :class:`SweepError` naming the file and the line."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            if header != COLUMNS:
                raise SweepError(f"{path}, line 1: columns {header}, expected {COLUMNS}")
            lines = []
            for row in reader:
                if len(row) != len(COLUMNS):
                    raise SweepError(f"{path}, line {reader.line_num}: {len(row)} fields, "
                                     f"expected {len(COLUMNS)}")
                lines.append(row)
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise SweepError(f"{path}: cannot read ({exc})") from exc
    df = pd.DataFrame(lines, columns=COLUMNS)
    try:
        return _typed(df)
    except (ValueError, TypeError) as exc:
        raise SweepError(f"{path}: {exc}") from exc


def _typed(df: pd.DataFrame) -> pd.DataFrame:
    """Columns to their types (bool, nullable bool, int, float, str); a value that does not
    convert raises ValueError naming the column and the line of a CSV with a header."""
    df = df.copy()

    def convert(col: str, fn: Any) -> pd.Series:
        out = []
        for n, v in enumerate(df[col]):
            try:
                out.append(fn(v))
            except (ValueError, TypeError) as exc:
                raise ValueError(f"line {n + 2}: column {col!r}: {v!r} ({exc})") from None
        return pd.Series(out, index=df.index, dtype=object)

    df["success"] = convert("success", _bool).astype(bool)
    df["within_limits"] = convert("within_limits", _bool_or_na).astype("boolean")
    for c in ("target", "attempts", *COUNT_FIELDS):
        df[c] = convert(c, int).astype(int)
    for c in ("pos_error", "rot_error", "limit_violation", "wall_time_s",
              "target_x", "target_y", "target_z"):  # Python's float() round-trips repr exactly
        df[c] = convert(c, lambda v: float("nan") if v is None else float(v)).astype(float)
    for c in ("message", "q", "status", "method", "arm", "task"):
        df[c] = df[c].astype(str)
    return df


def _bool(v: Any) -> bool:
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if str(v) in ("True", "False"):
        return str(v) == "True"
    raise ValueError("expected True or False")


def _bool_or_na(v: Any) -> Any:
    """True / False, or NA for a not-applicable check (None, NA, or "" in the CSV)."""
    if v is None or v is pd.NA or v == "":
        return pd.NA
    return _bool(v)


def _open_store(path: Path, cfg: SweepConfig, version: str, fresh: bool) -> set[tuple]:
    """The keys already in the store at ``path`` (empty when there is none or ``fresh``);
    refuses a store of other arguments or another code version, and a folder with a
    ``sweep.csv`` but no store (an older format), unless ``fresh``."""
    if fresh:
        return set()
    if not path.exists():
        csv_path = path.with_name("sweep.csv")
        if csv_path.exists():
            raise SweepError(f"{csv_path} has no store {path.name} beside it (a sweep of an older "
                             "version); rerun with --fresh to start over, or use another --out")
        return set()
    if path.stat().st_size == 0:   # what a crash while creating it leaves: a new store
        return set()
    try:
        with Store(path, KEY) as store:
            meta = store.meta()
            if "config" not in meta and len(store) == 0:  # created, never written: a new store
                return set()
            want = cfg.as_json()
            have = meta.get("config", {})
            if have != want:
                diff = {k: (have.get(k), want[k]) for k in want if have.get(k) != want[k]}
                raise SweepError(f"{path} holds a sweep with other arguments {diff} (stored, "
                                 "requested); use another --out folder, or --fresh to start over")
            if meta.get("code_version") != version:
                raise SweepError(
                    f"{path} was written by code version {meta.get('code_version')}, this is "
                    f"{version}; its rows would mix two versions: rerun with --fresh to start "
                    "over, or use another --out folder")
            return store.keys()
    except (StoreFull, StoreUnwritable) as exc:
        raise SweepError(str(exc)) from exc
    except StoreError as exc:
        raise SweepError(f"{exc}; rerun with --fresh to start over (the folder's sweep files are "
                         "removed), or use another --out folder") from exc


# ----------------------------------------------------------------------------- run
def resolve_methods(names: Iterable[str] | None, task: str, system: str, arm: models.Arm,
                    explicit: bool) -> tuple[list[MethodSpec], dict[str, str]]:
    """Method specs to run and {label: why not run} for the ones left out.

    Unknown names, bad parameters, a method that does not support the task or the system,
    or a peer that cannot represent the arm raise :class:`SweepError` when asked for
    explicitly; an unavailable method (missing package) is reported, never an error.
    """
    if names is None:
        names = [n for n in methods.available()]
        names += sorted(methods.unavailable())
    specs, skipped = [], {}
    for raw in names:
        spec = MethodSpec.parse(raw)
        if spec.name in methods.unavailable():
            skipped[spec.label] = f"unavailable: {methods.unavailable()[spec.name]}"
            continue
        try:
            e = methods.entry(spec.name)
            solver = spec.make()
        except methods.MethodError as exc:
            raise SweepError(str(exc)) from exc
        why = ""
        if task not in e.tasks:
            why = f"method {spec.name!r} supports task(s) {list(e.tasks)}, not {task!r}"
        elif system not in e.systems:
            why = f"method {spec.name!r} runs on system(s) {list(e.systems)}, not {system!r}"
        elif spec.one_call and system != CALL_SYSTEM:
            why = (f"{spec.label!r} calls methods.{'solve_many' if spec.form == 'many' else 'solve'}, "
                   f"which solves on the arm's {CALL_SYSTEM} model, not the {system!r} system; "
                   f"give {spec.call_spec!r}")
        elif hasattr(solver, "check_arm"):
            try:
                solver.check_arm(arm)
            except methods.MethodError as exc:
                why = str(exc)
        if why:
            if explicit:
                raise SweepError(why)
            skipped[spec.label] = why
            continue
        specs.append(spec)
    if not specs:
        raise SweepError(f"no method can run: {skipped or 'none given'}")
    return specs, skipped


@dataclass(frozen=True)
class Sweep:
    """A sweep: the arguments that fix its numbers (:attr:`config`), the methods and targets,
    where it writes (``out``) and how it runs.

    ``methods`` are method specs ``name[:param=value...]`` (a comma-separated string is split);
    None runs every available method that supports the task, system and arm.  ``jobs``: 1 in
    this process, N > 1 on a Dask LocalCluster of N processes, None every core; ``scheduler``:
    the address of a running Dask cluster instead.  ``fresh`` starts over in a folder that
    holds another sweep.  ``chunk_size``: jobs per task (default sized by the engine).
    ``max_rows`` stops after that many new rows (for tests of resuming); the summary and
    figures are written only once every (method, target) row is present.
    ``keep_store=False`` deletes ``sweep.sqlite`` once the sweep is complete (for reports).
    Bad values raise :class:`SweepError` when the sweep is made, before anything runs.
    """

    arm: str
    task: str = "position"
    targets: int = 20
    seed: int = 0
    methods: tuple[str, ...] | None = None
    out: Path = Path("sweep-out")
    end_frame: str | None = None
    locked_joints: tuple[str, ...] | None = None
    system: str = "known"
    restarts: int = DEFAULT_RESTARTS
    tol: float = 1e-4
    rot_tol: float = 1e-3
    max_iter: int = DEFAULT_MAX_ITER
    jobs: int | None = None
    scheduler: str | None = None
    fresh: bool = False
    chunk_size: int | None = None
    connect_timeout: float = engine.CONNECT_TIMEOUT_S
    max_rows: int | None = None
    progress: bool = False
    figures: bool = True
    keep_store: bool = True

    def __post_init__(self) -> None:
        names = self.methods
        if isinstance(names, str):
            names = [m.strip() for m in names.split(",") if m.strip()]
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen)
        set_("methods", None if names is None else tuple(names))
        set_("out", Path(self.out))
        if self.locked_joints is not None:
            set_("locked_joints", tuple(self.locked_joints))
        check_sizes(self.targets, self.seed, self.restarts, self.max_iter, self.tol, self.rot_tol,
                    self.chunk_size)
        if self.task not in TASKS:
            raise SweepError(f"task {self.task!r} is not one of {list(TASKS)}")
        try:
            engine.check_jobs(self.jobs, self.scheduler)
        except EngineError as exc:
            raise SweepError(str(exc)) from exc

    @property
    def config(self) -> SweepConfig:
        """The arguments that fix the sweep's numbers (kept in its store)."""
        return SweepConfig(str(self.arm), self.end_frame, self.locked_joints, self.task,
                           self.system, int(self.seed), float(self.tol), float(self.rot_tol),
                           int(self.max_iter), int(self.restarts))


#: the largest joint-update cap and restart count a sweep takes (the kernel counts in int64)
MAX_COUNT = 2 ** 31 - 1


def _whole(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def check_sizes(targets: Any, seed: Any, restarts: Any, max_iter: Any, tol: Any, rot_tol: Any,
                chunk_size: Any = None) -> None:
    """Each size an integer in its range and each tolerance a positive finite number, else a
    :class:`SweepError` naming it."""
    for name, v, lo in (("targets", targets, 1), ("seed", seed, 0), ("restarts", restarts, 0),
                        ("max_iter", max_iter, 1)):
        if not _whole(v) or not lo <= v <= MAX_COUNT:
            what = "a positive integer" if lo == 1 else "an integer >= 0"
            raise SweepError(f"{name} must be {what} (at most {MAX_COUNT}), got {v!r}")
    if chunk_size is not None and (not _whole(chunk_size) or chunk_size < 1):
        raise SweepError(f"chunk size must be a positive integer, got {chunk_size!r}")
    for name, v in (("tol", tol), ("rot_tol", rot_tol)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                or not (np.isfinite(v) and v > 0):
            raise SweepError(f"{name} must be a positive finite number, got {v!r}")


def run_sweep(*args: Any, **fields: Any) -> pd.DataFrame:
    """``execute(Sweep(*args, **fields))`` (or ``run_sweep(sweep)`` of a :class:`Sweep`):
    run or resume the sweep; returns the per-target rows as a DataFrame in key order (its
    ``attrs["engine"]`` holds the run's :class:`study.engine.RunStats` figures)."""
    if len(args) == 1 and isinstance(args[0], Sweep) and not fields:
        return execute(args[0])
    return execute(Sweep(*args, **fields))


def execute(sweep: Sweep) -> pd.DataFrame:
    """Run (or resume) ``sweep`` into ``sweep.out`` (:func:`run_sweep`).

    Raises :class:`SweepError` for bad input, an unusable store or cluster (nothing is
    written into a new folder then), ``models.ModelError`` for a bad arm.
    """
    sw = sweep
    methods_, out, jobs, scheduler = sw.methods, sw.out, sw.jobs, sw.scheduler
    task, system, fresh, progress = sw.task, sw.system, sw.fresh, sw.progress
    connect_timeout, chunk_size, max_rows = sw.connect_timeout, sw.chunk_size, sw.max_rows
    cfg = sw.config
    if out.exists() and not out.is_dir():
        raise SweepError(f"--out {out} is a file, not a folder; give a folder (new or a sweep's)")
    arm_model = cfg.load_arm()
    for raw in methods_ or ():  # unknown names fail now, before any cluster starts
        name = MethodSpec.parse(raw).name
        if name not in methods.unavailable():
            try:
                methods.entry(name)
            except methods.MethodError as exc:
                raise SweepError(str(exc)) from exc
    # a new sweep on Dask: start the cluster now, so that it starts and its workers import
    # while this process sets up the methods (the Robotics Toolbox takes seconds)
    starting = None
    if (jobs != 1 or scheduler is not None) and not (out / STORE).exists():
        starting = engine.Starting(jobs, scheduler, connect_timeout=connect_timeout,
                                   preload=_preload(methods_))
    executor = None
    try:
        specs, skipped = resolve_methods(methods_, task, system, arm_model, methods_ is not None)
        labels = [s.label for s in specs]
        n_targets = int(sw.targets)
        version = engine.code_version()
        have = _open_store(out / STORE, cfg, version, fresh)
        # target-major order: every method meets a slow spell of the machine on the same
        # targets, so time ratios between methods measured in one run stay fair
        missing = [(s.label, i) for i in range(n_targets) for s in specs
                   if (arm_model.name, task, s.label, i) not in have]
        total = len(labels) * n_targets
        done = total - len(missing)
        todo = missing if max_rows is None else missing[: max(0, int(max_rows))]
        workload = SweepWorkload(cfg, tuple(specs))
        stats = None
        if todo:
            try:  # before any file is written
                executor = starting.get() if starting is not None else engine.open_executor(
                    jobs, scheduler, connect_timeout=connect_timeout, preload=_preload(labels))
            except EngineError as exc:
                raise SweepError(str(exc)) from exc
            finally:
                starting = None
            executor.warm(workload)  # workers build their context while the client goes on
        if fresh:
            for name in OUTPUTS:
                (out / name).unlink(missing_ok=True)
        out.mkdir(parents=True, exist_ok=True)
        with Store(out / STORE, KEY) as store:
            store.set_meta(config=cfg.as_json(), code_version=version,
                           arguments={"targets": n_targets, "methods": labels})
            (out / "sweep.json").write_text(json.dumps(
                {**cfg.as_json(), "code_version": version, "targets": n_targets,
                 "methods": labels}, indent=2) + "\n")
            if done and todo and progress:
                print(f"resuming: {done} of {total} done", file=sys.stderr, flush=True)
            if todo:
                stats = _execute(workload, todo, executor, store, n_targets, labels, have,
                                 arm_model.name, chunk_size, progress)
                store.set_meta(last_run=stats.as_dict())  # for benchmarks and the curious
            rows = _store_rows(store, arm_model.name, task, labels, n_targets)
    except (StoreFull, StoreUnwritable) as exc:  # their message says what to do
        raise SweepError(str(exc)) from exc
    except StoreError as exc:
        raise SweepError(f"{exc}; rerun with --fresh to start over (the folder's sweep files are "
                         "removed), or use another --out folder") from exc
    except EngineError as exc:
        raise SweepError(str(exc)) from exc
    except OSError as exc:  # the folder or sweep.json cannot be written
        raise SweepError(f"{out}: cannot write ({exc}); make the folder writable or use another "
                         "--out folder") from exc
    finally:
        if starting is not None:  # started for nothing (bad input, nothing to do)
            starting.close()
        if executor is not None:
            executor.close()
    try:
        write_csv(out / "sweep.csv", COLUMNS, rows)
        df = _typed(pd.DataFrame(rows, columns=COLUMNS))
        if len(df) == total:
            summary = summarize(df)
            summary.to_csv(out / "summary.csv", index=False)
            (out / "summary.md").write_text(summary_markdown(summary, cfg, n_targets, specs,
                                                             skipped, df))
            if sw.figures:
                plot(df, cfg, out)
            if not sw.keep_store:
                (out / STORE).unlink()
    except OSError as exc:
        raise SweepError(f"{out}: cannot write the exports ({exc}); the rows are kept in "
                         f"{out / STORE}: free space or make the folder writable and rerun") from exc
    except ValueError as exc:   # a stored value of the wrong type (an edited store)
        raise SweepError(f"{out / STORE}: {exc}; rerun with --fresh to start over") from exc
    df.attrs["engine"] = stats.as_dict() if stats is not None else {}
    return df


def _preload(names: Iterable[str] | None) -> list[str]:
    """Modules for the local workers' fork server: the sweep, and the slow peers named."""
    if names is None:
        names = list(PRELOAD)
    found = []
    for n in names:
        try:
            found.append(MethodSpec.parse(n).name)
        except SweepError:  # reported by resolve_methods
            pass
    return ["study.sweep", *(m for n in found for m in PRELOAD.get(n, ()))]


def _store_rows(store: Store, arm: str, task: str, labels: list[str],
                targets: int) -> list[dict[str, Any]]:
    """The sweep's rows in key order (method as listed, then target)."""
    rank = {m: k for k, m in enumerate(labels)}
    for r in store.rows():
        if isinstance(r.get("target"), bool) or not isinstance(r.get("target"), int):
            raise StoreError(f"{store.path}: the row keyed {tuple(r.get(k) for k in KEY)} has "
                             f"target {r.get('target')!r}, not an integer: the file was edited "
                             "or is damaged")
    rows = [r for r in store.rows() if r.get("arm") == arm and r.get("task") == task
            and r.get("method") in rank and 0 <= int(r.get("target", -1)) < targets]
    rows.sort(key=lambda r: (rank[r["method"]], r["target"]))
    for r in rows:
        if list(r) != COLUMNS:
            raise StoreError(f"{store.path}: the row keyed {tuple(r[k] for k in KEY)} has "
                             f"columns {list(r)}, expected {COLUMNS}")
    return rows


def _execute(workload: SweepWorkload, todo: list[tuple[str, int]], executor: Any, store: Store,
             targets: int, labels: list[str], have: set[tuple], arm: str,
             chunk_size: int | None, progress: bool) -> engine.RunStats:
    """Run ``todo`` on the engine, each chunk into the store in one transaction, with a
    progress bar of targets done (every method's row present)."""
    task = workload.cfg.task
    left = {i: sum((arm, task, m, i) not in have for m in labels) for i in range(targets)}
    complete = sum(v == 0 for v in left.values())
    bar = engine.Progress(targets, complete, "targets", enabled=progress)
    new = 0

    def on_chunk(result: engine.ChunkResult) -> None:
        nonlocal complete, new
        inserted, ignored = store.write(result.rows)
        if ignored:  # another client wrote them first: kept once by the key constraint
            print(f"note: {ignored} row(s) already in {store.path} were not written twice",
                  file=sys.stderr)
        for r in result.rows:
            left[r["target"]] -= 1
            complete += left[r["target"]] == 0
        new += len(result.rows)
        bar.update(complete, new / len(todo))

    try:
        return engine.run(workload, todo, executor, on_chunk, size=chunk_size)
    finally:
        bar.close()


# ----------------------------------------------------------------------------- CLI
def _cli_number(cast, ok, what: str):
    """An argparse type: ``cast(text)`` that must satisfy ``ok``, else an error naming ``what``."""
    def parse(text: str):
        try:
            v = cast(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from exc
        if not ok(v):
            raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
        return v
    return parse


_positive_int = _cli_number(int, lambda v: v >= 1, "a positive integer")
_nonnegative_int = _cli_number(int, lambda v: v >= 0, "an integer >= 0")
_positive_float = _cli_number(float, lambda v: v > 0 and np.isfinite(v), "a positive number")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--arm", required=True,
                   help=f"catalog name ({', '.join(sorted(models.CATALOG))}) or a URDF path")
    p.add_argument("--end-frame", help="end frame (required for a URDF path)")
    p.add_argument("--lock", default=None,
                   help="comma-separated joints to lock at their neutral value, added to the "
                        "arm's own locks (panda: its finger joints) (default: the arm's own)")
    p.add_argument("--task", choices=TASKS, default="position",
                   help="position, or pose (position and orientation) (default position)")
    p.add_argument("--system", choices=("known", "unknown", "broyden"), default="known",
                   help="where the Jacobian comes from (default known)")
    p.add_argument("--targets", type=_positive_int, default=20,
                   help="number of random targets (default 20)")
    p.add_argument("--seed", type=_nonnegative_int, default=0,
                   help="seed of the targets and starts, an integer >= 0 (default 0)")
    p.add_argument("--methods", default=None,
                   help="comma-separated method specs name[:param=value...] "
                        "(default: every available method that supports the task and arm)")
    p.add_argument("--restarts", type=_nonnegative_int, default=DEFAULT_RESTARTS,
                   help=f"random restarts after a failed attempt (default {DEFAULT_RESTARTS})")
    p.add_argument("--max-iter", type=_positive_int, default=DEFAULT_MAX_ITER,
                   help=f"joint-update cap per attempt (default {DEFAULT_MAX_ITER})")
    p.add_argument("--tol", type=_positive_float, default=1e-4, help="position tolerance [m] (default 1e-4)")
    p.add_argument("--rot-tol", type=_positive_float, default=1e-3,
                   help="orientation tolerance [rad], pose task (default 1e-3)")
    p.add_argument("--out", default=None, help="output folder (default sweep-out/ARM_TASK_sSEED)")
    run = p.add_argument_group("execution (results are the same whatever the execution)")
    run.add_argument("--jobs", type=_positive_int, default=None,
                     help="1: run in this process; N: a Dask LocalCluster of N worker processes, "
                          "started and closed by the sweep (default: one per core)")
    run.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="run on a running Dask cluster instead, e.g. tcp://host:8786 (started "
                          "with `dask scheduler` and `dask worker ADDRESS`; every worker needs "
                          "this project at the same code version)")
    run.add_argument("--connect-timeout", type=_positive_float, default=engine.CONNECT_TIMEOUT_S,
                     help=f"seconds to wait for --scheduler (default {engine.CONNECT_TIMEOUT_S:g})")
    run.add_argument("--chunk-size", type=_positive_int, default=None,
                     help="(method, target) rows per task (default: about "
                          f"{engine.CHUNKS_PER_WORKER} tasks per worker, at most {engine.MAX_CHUNK})")
    run.add_argument("--fresh", action="store_true",
                     help="start over in a folder that holds another sweep (other arguments or "
                          "code version): its files are removed")


def cli_locks(arm: str, lock: str | None) -> list[str] | None:
    """``--lock`` added to the catalog arm's own locked joints (None: the arm's own)."""
    if lock is None:
        return None
    extra = [j.strip() for j in lock.split(",") if j.strip()]
    own = list(models.CATALOG[arm].locked_joints) if arm in models.CATALOG else []
    return list(dict.fromkeys(own + extra))


def main(args: argparse.Namespace) -> int:
    arm_tag = Path(args.arm).stem if args.arm not in models.CATALOG else args.arm
    out = args.out or f"sweep-out/{arm_tag}_{args.task}_s{args.seed}"
    try:
        rows = run_sweep(
            args.arm, args.task, args.targets, args.seed, args.methods, out,
            end_frame=args.end_frame,
            locked_joints=cli_locks(args.arm, args.lock),
            system=args.system, restarts=args.restarts, tol=args.tol, rot_tol=args.rot_tol,
            max_iter=args.max_iter, jobs=args.jobs, scheduler=args.scheduler,
            fresh=args.fresh, chunk_size=args.chunk_size, connect_timeout=args.connect_timeout,
            progress=True,
        )
    except (SweepError, models.ModelError, methods.MethodError) as exc:
        print(f"python -m study sweep: error: {exc}", file=sys.stderr)
        return 2
    summary_md = Path(out) / "summary.md"
    print(summary_md.read_text() if summary_md.exists() else rows.to_string())
    print(f"wrote {out}/{STORE}, sweep.csv, summary.csv, summary.md, success_vs_budget.png, "
          "wall_time.png")
    return 0
