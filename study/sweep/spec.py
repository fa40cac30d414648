"""What a sweep is: its method specs (:class:`MethodSpec`) and the arguments that fix its
numbers (:class:`SweepConfig`), shared by the runner (:mod:`study.sweep`) and its report
(:mod:`study.sweep.report`)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

import methods
import models

TASKS = ("position", "pose")
#: the default restart policy, ik_LM's own: many short searches from random starts
DEFAULT_RESTARTS, DEFAULT_MAX_ITER = 20, 30


class SweepError(Exception):
    """Bad sweep input (arm, task, methods, sizes, an out folder of another sweep)."""


# ----------------------------------------------------------------------------- config
#: a spec ending in this is called through :func:`methods.solve` (:class:`OneCall`)
ONE_CALL = "/solve"
#: a spec ending in this is called through :func:`methods.solve_many` (:class:`ManyCall`)
MANY_CALL = "/many"
#: the call forms a spec can end in, and the system they run on (``methods.solve`` and
#: ``methods.solve_many`` solve on the arm's known model)
CALL_FORMS = {ONE_CALL: "solve", MANY_CALL: "many"}
CALL_SYSTEM = "known"


class OneCall:
    """A row that calls the one-call API, as a user does and as ``python -m study bench``
    times it: ``methods.solve(arm, target, q0=q0, method=SPEC, tol=tol, max_iter=max_iter,
    restarts=0, limits=...)`` per attempt (the sweep's restarts are outside, as for every
    row).  For a compiled kernel method that is :func:`methods.solve`'s fast path."""

    def __init__(self, spec: str):
        self.spec, self.arm = spec, None

    def check_arm(self, arm: models.Arm) -> None:
        self.arm = arm

    def _arm(self) -> models.Arm:
        if self.arm is None:
            raise methods.InvalidProblem(f"{type(self).__name__}.solve before check_arm(arm)")
        return self.arm

    def solve(self, problem: methods.Problem, system: Any, task: str | None = None) -> Any:
        return methods.solve(self._arm(), problem.target, rotation=problem.target_rotation,
                             q0=problem.q0, method=self.spec, tol=problem.tol,
                             rot_tol=problem.rot_tol, restarts=0, max_iter=problem.max_iter,
                             limits=problem.enforce_limits)


class ManyCall(OneCall):
    """Rows that are solved together: :func:`methods.solve_many` over the targets of a chunk
    that this method still has to solve, one call per attempt of the sweep's restart policy
    (``q0`` the rows' starts of that attempt, ``restarts=0``, ``threads=1``: a worker is one
    thread).  Row i of such a call is ``methods.solve`` of target i from the same start (the
    contract of :func:`methods.solve_many`), so a ``/many`` row equals the ``/solve`` row of
    the same method but for its wall time: the call's time split evenly over its rows.  Only
    the compiled kernel methods batch (:data:`methods.kernel.methods.KERNEL_METHODS`); a
    Python method would loop over ``methods.solve`` inside and drop its solver counts."""

    def solve_rows(self, targets: np.ndarray, rotations: np.ndarray | None, starts: np.ndarray,
                   tol: float, rot_tol: float, max_iter: int) -> Any:
        """One attempt for every row: ``methods.solve_many``'s :class:`methods.BatchResult`."""
        return methods.solve_many(self._arm(), targets, rotations=rotations, q0=starts,
                                  method=self.spec, tol=tol, rot_tol=rot_tol, restarts=0,
                                  max_iter=max_iter, limits=True, threads=1)

    def solve(self, problem: methods.Problem, system: Any, task: str | None = None) -> Any:
        R = None if problem.target_rotation is None else problem.target_rotation[None]
        return self.solve_rows(np.asarray(problem.target, float)[None], R, np.asarray(problem.q0)[None],
                               problem.tol, problem.rot_tol, problem.max_iter)


@dataclass(frozen=True)
class MethodSpec:
    """``name`` or ``name:param=value:param=value``, optionally ending in ``/solve`` (the row
    calls :func:`methods.solve` with that method, :class:`OneCall`) or ``/many`` (the rows of a
    chunk call :func:`methods.solve_many` together, :class:`ManyCall`); the label is the spec
    as written, ``form`` says which call (``"method"``: the registered method's own
    ``solve(problem, system)``)."""

    label: str
    name: str
    params: tuple[tuple[str, Any], ...] = ()
    form: str = "method"

    @property
    def one_call(self) -> bool:
        return self.form != "method"

    @classmethod
    def parse(cls, spec: str) -> MethodSpec:
        text = spec.strip()
        for suffix, form in CALL_FORMS.items():
            if text.endswith(suffix):
                base = cls.parse(text[: -len(suffix)])
                return cls(text, base.name, base.params, form)
        parts = text.split(":")
        params = []
        for p in parts[1:]:
            key, sep, value = p.partition("=")
            if not sep or not key:
                raise SweepError(f"method spec {spec!r}: expected name:param=value, got {p!r}")
            params.append((key.strip(), _literal(value.strip())))
        return cls(spec.strip(), parts[0].strip(), tuple(params))

    @property
    def call_spec(self) -> str:
        """The spec without its call form (what methods.solve / solve_many are given)."""
        for suffix in CALL_FORMS:
            if self.label.endswith(suffix):
                return self.label[: -len(suffix)]
        return self.label

    def make(self) -> Any:
        method = methods.get(self.name, **dict(self.params))   # a bad name or parameter: named here
        if self.form == "method":
            return method
        if self.form == "many" and self.name not in methods.kernel.methods.KERNEL_METHODS:
            raise SweepError(f"method spec {self.label!r}: {MANY_CALL} batches the compiled kernel "
                             f"methods ({', '.join(methods.kernel.methods.KERNEL_METHODS)}); "
                             f"{self.name!r} solves one target a call: use {self.call_spec!r} "
                             f"or {self.call_spec + ONE_CALL!r}")
        return (ManyCall if self.form == "many" else OneCall)(self.call_spec)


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
