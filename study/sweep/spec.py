"""What a sweep is: its method specs (:class:`MethodSpec`) and the arguments that fix its
numbers (:class:`SweepConfig`), shared by the runner (:mod:`study.sweep`) and its report
(:mod:`study.sweep.report`)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any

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


class OneCall:
    """A row that calls the one-call API, as a user does and as ``python -m study bench``
    times it: ``methods.solve(arm, target, q0=q0, method=SPEC, tol=tol, max_iter=max_iter,
    restarts=0, limits=...)`` per attempt (the sweep's restarts are outside, as for every
    row).  For a compiled kernel method that is :func:`methods.solve`'s fast path."""

    def __init__(self, spec: str):
        self.spec, self.arm = spec, None

    def check_arm(self, arm: models.Arm) -> None:
        self.arm = arm

    def solve(self, problem: methods.Problem, system: Any, task: str | None = None) -> Any:
        if self.arm is None:
            raise methods.InvalidProblem("OneCall.solve before check_arm(arm)")
        return methods.solve(self.arm, problem.target, rotation=problem.target_rotation,
                             q0=problem.q0, method=self.spec, tol=problem.tol,
                             rot_tol=problem.rot_tol, restarts=0, max_iter=problem.max_iter,
                             limits=problem.enforce_limits)


@dataclass(frozen=True)
class MethodSpec:
    """``name`` or ``name:param=value:param=value``, optionally ending in ``/solve`` (the row
    calls :func:`methods.solve` with that method, :class:`OneCall`); the label is the spec
    as written."""

    label: str
    name: str
    params: tuple[tuple[str, Any], ...] = ()
    one_call: bool = False

    @classmethod
    def parse(cls, spec: str) -> MethodSpec:
        text = spec.strip()
        if text.endswith(ONE_CALL):
            base = cls.parse(text[: -len(ONE_CALL)])
            return cls(text, base.name, base.params, True)
        parts = text.split(":")
        params = []
        for p in parts[1:]:
            key, sep, value = p.partition("=")
            if not sep or not key:
                raise SweepError(f"method spec {spec!r}: expected name:param=value, got {p!r}")
            params.append((key.strip(), _literal(value.strip())))
        return cls(spec.strip(), parts[0].strip(), tuple(params))

    def make(self) -> Any:
        if self.one_call:
            methods.get(self.name, **dict(self.params))   # a bad name or parameter: named here
            return OneCall(self.label[: -len(ONE_CALL)])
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
