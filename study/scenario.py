"""The paper's Section 4 scenario built from the config: arm, problem, systems, runs."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

import methods
import models

from .config import method_params


@lru_cache(maxsize=None)
def arm_named(name: str) -> models.Arm:
    return models.load_arm(name)


@dataclass(frozen=True)
class Scenario:
    arm_name: str
    q0: tuple[float, ...]
    target: tuple[float, ...]
    tol: float
    norm: str
    stop_test: str
    max_iter: int
    unknown: tuple[tuple[str, Any], ...]

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> "Scenario":
        s = cfg["scenario"]
        return cls(
            s["arm"], tuple(np.radians(s["q0_deg"])), tuple(map(float, s["target"])),
            float(s["tol"]), s["norm"], s["stop_test"], int(s["max_iter"]),
            tuple(sorted(cfg["unknown"].items())),
        )

    @property
    def arm(self) -> models.Arm:
        return arm_named(self.arm_name)

    def problem(self, **overrides: Any) -> methods.Problem:
        kw = dict(q0=np.array(self.q0), target=np.array(self.target), tol=self.tol,
                  norm=self.norm, stop_test=self.stop_test, max_iter=self.max_iter)
        kw.update(overrides)
        return methods.Problem(**kw)

    def system(self, kind: str, **overrides: Any) -> methods.System:
        params = dict(self.unknown) if kind in ("unknown", "broyden") else {}
        params.update(overrides)
        return methods.make_system(self.arm, kind, **params)

    def solve(self, name: str, params: dict[str, Any], kind: str,
              system_params: dict[str, Any] | None = None, **problem_overrides: Any
              ) -> methods.IKResult:
        """One run of method ``name`` on system ``kind``."""
        method = methods.get(name, **params)
        return method.solve(self.problem(**problem_overrides),
                            self.system(kind, **(system_params or {})))

    def solve_spec(self, spec: dict[str, Any], kind: str, **kw: Any) -> methods.IKResult:
        name, params = method_params(spec)
        return self.solve(name, params, kind, **kw)
