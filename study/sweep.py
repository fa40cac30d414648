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

Output (``out``): ``sweep.json`` (the arguments that fix the numbers), ``sweep.csv`` (one
row per method and target, appended and flushed as it goes; a rerun with the same arguments
skips the rows already written), ``summary.csv``, ``summary.md`` and figures
``success_vs_budget.png`` and ``wall_time.png``.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pandas as pd
import pinocchio as pin

import methods
import models

from .sweep_report import plot, summarize, summary_markdown

TASKS = ("position", "pose")
COUNT_FIELDS = ("joint_updates", "jacobian_updates", "observations", "secant_updates",
                "solver_calls", "solver_iterations")
COLUMNS = (["arm", "task", "method", "target", "attempts", "success", "status",
            "pos_error", "rot_error", "within_limits", "limit_violation"]
           + list(COUNT_FIELDS)
           + ["wall_time_s", "target_x", "target_y", "target_z", "q", "message"])
LIMIT_SLACK = 1e-9
#: the default restart policy, ik_LM's own: many short searches from random starts
DEFAULT_RESTARTS, DEFAULT_MAX_ITER = 20, 30


class SweepError(Exception):
    """Bad sweep input (arm, task, methods, sizes, an out folder of another sweep)."""


# ----------------------------------------------------------------------------- config
@dataclass(frozen=True)
class MethodSpec:
    """``name`` or ``name:param=value:param=value``; the label is the spec as written."""

    label: str
    name: str
    params: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def parse(cls, spec: str) -> MethodSpec:
        parts = spec.strip().split(":")
        params = []
        for p in parts[1:]:
            key, sep, value = p.partition("=")
            if not sep or not key:
                raise SweepError(f"method spec {spec!r}: expected name:param=value, got {p!r}")
            params.append((key.strip(), _literal(value.strip())))
        return cls(spec.strip(), parts[0].strip(), tuple(params))

    def make(self) -> Any:
        return methods.get(self.name, **dict(self.params))


def _literal(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return {"True": True, "False": False, "None": None}.get(text, text)


@dataclass(frozen=True)
class SweepConfig:
    """Everything that fixes a sweep's numbers (the methods and target count do not: rows are
    keyed by (method, target) and target i is the same whatever the number of targets)."""

    arm: str
    end_frame: str | None = None
    locked_joints: tuple[str, ...] | None = None
    task: str = "position"
    system: str = "known"
    seed: int = 0
    tol: float = 1e-4
    rot_tol: float = 1e-3
    max_iter: int = DEFAULT_MAX_ITER
    restarts: int = DEFAULT_RESTARTS

    def load_arm(self) -> models.Arm:
        locked = None if self.locked_joints is None else list(self.locked_joints)
        return models.load_arm(self.arm, self.end_frame, locked)

    def as_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["locked_joints"] = None if self.locked_joints is None else list(self.locked_joints)
        return d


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
    pos = float(np.linalg.norm(T.translation - target))
    rot = float(np.linalg.norm(pin.log3(R_target @ T.rotation.T))) if R_target is not None else 0.0
    violation = float(max(0.0, np.max(arm.lower - q), np.max(q - arm.upper)))
    within = violation <= LIMIT_SLACK
    ok = pos < cfg.tol and within and (R_target is None or rot < cfg.rot_tol)
    return Judgement(bool(ok), pos, rot, bool(within), violation)


# ----------------------------------------------------------------------------- worker
@dataclass
class _Context:
    cfg: SweepConfig
    arm: models.Arm
    judge_arm: models.Arm
    system: Any
    solvers: dict[str, Any] = field(default_factory=dict)


_CTX: _Context | None = None


def _init(cfg: SweepConfig, specs: list[MethodSpec]) -> None:
    global _CTX
    arm = cfg.load_arm()
    _CTX = _Context(cfg, arm, cfg.load_arm(), methods.make_system(arm, cfg.system),
                    {s.label: s.make() for s in specs})


def solve_target(label: str, i: int) -> dict[str, Any]:
    """One row: method ``label`` on target ``i``, with the restart policy; needs :func:`_init`."""
    ctx = _CTX
    assert ctx is not None, "worker not initialised"  # internal invariant, not input checking
    cfg, arm = ctx.cfg, ctx.arm
    method = ctx.solvers[label]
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
    return {
        "arm": arm.name, "task": cfg.task, "method": label, "target": i,
        "attempts": attempts, "success": verdict.success, "status": status,
        "pos_error": verdict.pos_error, "rot_error": verdict.rot_error,
        "within_limits": verdict.within_limits, "limit_violation": verdict.limit_violation,
        **totals, "wall_time_s": wall,
        "target_x": target[0], "target_y": target[1], "target_z": target[2],
        "q": " ".join(repr(float(x)) for x in np.asarray(q, float)),
        "message": message.replace("\n", " ")[:300],
    }


# ----------------------------------------------------------------------------- files
def read_rows(path: Path) -> pd.DataFrame:
    """Rows already written; a last line cut by an interruption is removed from the file."""
    if not path.exists():
        return pd.DataFrame(columns=COLUMNS)
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        data = data[: data.rfind(b"\n") + 1]
        path.write_bytes(data)
    if not data.strip():
        path.write_bytes(b"")
        return pd.DataFrame(columns=COLUMNS)
    df = pd.read_csv(path, dtype=str, keep_default_na=False, na_values=[])  # exact floats below
    if list(df.columns) != COLUMNS:
        raise SweepError(f"{path} has columns {list(df.columns)}, expected {COLUMNS}")
    return _typed(df)


def _typed(df: pd.DataFrame) -> pd.DataFrame:
    df = df.copy()
    df["success"] = df["success"].map(lambda v: v if isinstance(v, bool) else str(v) == "True")
    df["within_limits"] = df["within_limits"].map(_bool_or_na).astype("boolean")
    for c in ("target", "attempts", *COUNT_FIELDS):
        df[c] = df[c].map(int).astype(int)
    for c in ("pos_error", "rot_error", "limit_violation", "wall_time_s",
              "target_x", "target_y", "target_z"):  # Python's float() round-trips repr exactly
        df[c] = df[c].map(float).astype(float)
    for c in ("message", "q", "status", "method", "arm", "task"):
        df[c] = df[c].astype(str)
    return df


def _bool_or_na(v: Any) -> Any:
    """True / False, or NA for a not-applicable check (None, NA, or "" in the CSV)."""
    if v is None or v is pd.NA:
        return pd.NA
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    return {"True": True, "False": False}.get(str(v), pd.NA)


def _check_meta(out: Path, cfg: SweepConfig) -> None:
    meta = out / "sweep.json"
    want = cfg.as_json()
    if meta.exists():
        have = json.loads(meta.read_text())
        if have != want:
            diff = {k: (have.get(k), want[k]) for k in want if have.get(k) != want[k]}
            raise SweepError(
                f"{out} holds a sweep with other arguments {diff} (written, requested); "
                "use another --out folder or delete it"
            )
    else:
        meta.write_text(json.dumps(want, indent=2) + "\n")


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


def run_sweep(
    arm: str, task: str = "position", targets: int = 20, seed: int = 0,
    methods_: Iterable[str] | None = None, out: str | Path = "sweep-out", *,
    end_frame: str | None = None, locked_joints: Iterable[str] | None = None,
    system: str = "known", restarts: int = DEFAULT_RESTARTS, tol: float = 1e-4,
    rot_tol: float = 1e-3, max_iter: int = DEFAULT_MAX_ITER, jobs: int | None = None,
    max_rows: int | None = None,
    progress: bool = False, figures: bool = True, **kwargs: Any,
) -> pd.DataFrame:
    """Run (or resume) a sweep into ``out``; returns the per-target rows as a DataFrame.

    ``methods_`` (alias keyword ``methods``) are method specs ``name[:param=value...]``;
    None runs every available method that supports the task, system and arm.
    ``max_rows`` stops after that many new rows (for tests of resuming); the summary and
    figures are written only once every (method, target) row is present.
    Raises :class:`SweepError` for bad input (``models.ModelError`` for a bad arm).
    """
    if "methods" in kwargs:
        methods_ = kwargs.pop("methods")
    if kwargs:
        raise TypeError(f"run_sweep() got unexpected keyword(s) {sorted(kwargs)}")
    if isinstance(methods_, str):
        methods_ = [m for m in methods_.split(",") if m.strip()]
    if int(targets) < 1:
        raise SweepError(f"targets must be a positive number, got {targets}")
    if task not in TASKS:
        raise SweepError(f"task {task!r} is not one of {list(TASKS)}")
    if int(restarts) < 0 or int(max_iter) < 1 or not (tol > 0 and rot_tol > 0):
        raise SweepError("restarts must be >= 0, max_iter >= 1, tol and rot_tol > 0")
    cfg = SweepConfig(str(arm), end_frame, None if locked_joints is None else tuple(locked_joints),
                      task, system, int(seed), float(tol), float(rot_tol), int(max_iter),
                      int(restarts))
    arm_model = cfg.load_arm()
    specs, skipped = resolve_methods(methods_, task, system, arm_model, methods_ is not None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _check_meta(out, cfg)
    path = out / "sweep.csv"
    done = read_rows(path)
    have = set(zip(done["method"], done["target"]))
    # target-major order: every method meets a slow spell of the machine on the same targets,
    # so time ratios between methods measured in one run stay fair
    todo = [(s.label, i) for i in range(int(targets)) for s in specs if (s.label, i) not in have]
    if max_rows is not None:
        todo = todo[: max(0, int(max_rows))]
    jobs = (os.cpu_count() or 1) if jobs is None else max(1, int(jobs))
    new = _execute(cfg, specs, todo, path, jobs, progress)
    frames = [f for f in (done, pd.DataFrame(new, columns=COLUMNS)) if len(f)]
    rows = _typed(pd.concat(frames, ignore_index=True) if frames else done)
    labels = [s.label for s in specs]
    rows = rows[rows["method"].isin(labels) & (rows["target"] < int(targets))]
    rows = rows.sort_values(["method", "target"], key=_method_order(labels)).reset_index(drop=True)
    if len(rows) == len(labels) * int(targets):
        summary = summarize(rows)
        summary.to_csv(out / "summary.csv", index=False)
        (out / "summary.md").write_text(summary_markdown(summary, cfg, int(targets), specs, skipped))
        if figures:
            plot(rows, cfg, out)
    return rows


def _method_order(labels: list[str]):
    rank = {m: k for k, m in enumerate(labels)}
    return lambda col: col.map(rank) if col.name == "method" else col


def _execute(cfg: SweepConfig, specs: list[MethodSpec], todo: list[tuple[str, int]],
             path: Path, jobs: int, progress: bool) -> list[dict[str, Any]]:
    new: list[dict[str, Any]] = []
    if not todo:
        return new
    bar = _Progress(len(todo), enabled=progress)
    header = not path.exists() or path.stat().st_size == 0
    with path.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        if header:
            writer.writeheader()
            fh.flush()

        def emit(row: dict[str, Any]) -> None:
            writer.writerow(row)
            fh.flush()
            new.append(row)
            bar.step()

        if jobs == 1 or len(todo) == 1:
            _init(cfg, specs)
            for label, i in todo:
                emit(solve_target(label, i))
        else:
            with ProcessPoolExecutor(max_workers=jobs, initializer=_init,
                                     initargs=(cfg, specs)) as pool:
                pending = set()
                it = iter(todo)
                for label, i in it:  # keep a bounded number of tasks in flight
                    pending.add(pool.submit(solve_target, label, i))
                    if len(pending) >= 4 * jobs:
                        finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in finished:
                            emit(fut.result())
                for fut in pending:
                    emit(fut.result())
    bar.close()
    return new


class _Progress:
    """A one-line progress bar on stderr: ``[#####.....] 50/100 12.3 s``."""

    def __init__(self, total: int, enabled: bool, width: int = 30):
        self.total, self.enabled, self.width = total, enabled, width
        self.n, self.t0, self.last = 0, time.perf_counter(), 0.0

    def step(self) -> None:
        self.n += 1
        now = time.perf_counter()
        if self.enabled and (now - self.last > 0.2 or self.n == self.total):
            self.last = now
            k = int(self.width * self.n / self.total)
            sys.stderr.write(f"\r[{'#' * k}{'.' * (self.width - k)}] {self.n}/{self.total} "
                             f"{now - self.t0:.1f} s")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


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
                   help="comma-separated joints to lock at their neutral value")
    p.add_argument("--task", choices=TASKS, default="position")
    p.add_argument("--system", choices=("known", "unknown", "broyden"), default="known")
    p.add_argument("--targets", type=_positive_int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--methods", default=None,
                   help="comma-separated method specs name[:param=value...] "
                        "(default: every available method that supports the task and arm)")
    p.add_argument("--restarts", type=_nonnegative_int, default=DEFAULT_RESTARTS,
                   help=f"random restarts after a failed attempt (default {DEFAULT_RESTARTS})")
    p.add_argument("--max-iter", type=_positive_int, default=DEFAULT_MAX_ITER,
                   help=f"joint-update cap per attempt (default {DEFAULT_MAX_ITER})")
    p.add_argument("--tol", type=_positive_float, default=1e-4, help="position tolerance [m]")
    p.add_argument("--rot-tol", type=_positive_float, default=1e-3,
                   help="orientation tolerance [rad] (pose)")
    p.add_argument("--out", default=None, help="output folder (default sweep-out/ARM_TASK_sSEED)")
    p.add_argument("--jobs", type=_positive_int, default=None, help="worker processes (all cores)")


def main(args: argparse.Namespace) -> int:
    arm_tag = Path(args.arm).stem if args.arm not in models.CATALOG else args.arm
    out = args.out or f"sweep-out/{arm_tag}_{args.task}_s{args.seed}"
    try:
        rows = run_sweep(
            args.arm, args.task, args.targets, args.seed, args.methods, out,
            end_frame=args.end_frame,
            locked_joints=None if args.lock is None else [j for j in args.lock.split(",") if j],
            system=args.system, restarts=args.restarts, tol=args.tol, rot_tol=args.rot_tol,
            max_iter=args.max_iter, jobs=args.jobs, progress=True,
        )
    except (SweepError, models.ModelError, methods.MethodError) as exc:
        print(f"python -m study sweep: error: {exc}", file=sys.stderr)
        return 2
    summary_md = Path(out) / "summary.md"
    print(summary_md.read_text() if summary_md.exists() else rows.to_string())
    print(f"wrote {out}/sweep.csv, summary.csv, summary.md, success_vs_budget.png, wall_time.png")
    return 0
