"""The section's scenarios: the suite's evaluation split, a pose variant, and a reference posture.

Position task: :func:`study.suites.suite.scenarios` of the default config (the suite's band, tol,
stop test and limits), the first ``n`` evaluation seeds.  Pose task: the same arm settings and
band, scenario i drawn by ``numpy.random.default_rng([crc32(arm), crc32("pose"), seed])`` (q0
and q1 uniform within the limits, target pose = the end frame's pose at q1, line length in the
band; rot_tol 1e-3 rad).  Reference posture q_ref of every scenario:
``default_rng([crc32(arm), crc32("q_ref"), seed])``, uniform in the central ``fraction`` of each
joint's range (a range wider than 2 pi taken as [-pi, pi]).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

import numpy as np

import methods
from study.config import load_config
from study.scenario import arm_named
from study.suites.suite import SuiteError, arm_band, scenarios as suite_scenarios

POSE_ROT_TOL = 1e-3


@dataclass(frozen=True)
class Case:
    """One scenario of the section: the suite's fields, the task, q_ref, the target rotation."""

    arm: str
    task: str
    index: int
    seed: int
    q0: tuple[float, ...]
    target: tuple[float, ...]
    rotation: tuple[tuple[float, ...], ...] | None
    q_ref: tuple[float, ...]
    tol: float
    stop_test: str
    enforce_limits: bool

    def problem(self, secondary: methods.Secondary | None, max_iter: int) -> methods.Problem:
        R = None if self.rotation is None else np.array(self.rotation)
        return methods.Problem(q0=np.array(self.q0), target=np.array(self.target), tol=self.tol,
                               stop_test=self.stop_test, max_iter=max_iter,
                               enforce_limits=self.enforce_limits, target_rotation=R,
                               rot_tol=POSE_ROT_TOL, secondary=secondary)


def reference_posture(arm: str, seed: int, fraction: float) -> np.ndarray:
    a = arm_named(arm)
    rng = np.random.default_rng([zlib.crc32(arm.encode()), zlib.crc32(b"q_ref"), int(seed)])
    lo, hi = np.maximum(a.lower, -np.pi), np.minimum(a.upper, np.pi)
    mid, half = (lo + hi) / 2, (hi - lo) / 2 * fraction
    return mid + half * (2 * rng.random(a.dof) - 1)


def _pose_draw(arm: str, seed: int, band: tuple[float, float], max_draws: int):
    a = arm_named(arm)
    rng = np.random.default_rng([zlib.crc32(arm.encode()), zlib.crc32(b"pose"), int(seed)])
    for _ in range(int(max_draws)):
        q0, q1 = a.random_configuration(rng), a.random_configuration(rng)
        T = a.placement(q1)
        if band[0] <= float(np.linalg.norm(T.translation - a.fk(q0))) <= band[1]:
            return q0, T.translation.copy(), T.rotation.copy()
    raise SuiteError(f"redundancy: no pose scenario of {arm} in the band {band} in {max_draws} draws")


def cases(arm: str, task: str, n: int, fraction: float, cfg: dict[str, Any] | None = None,
          split: str = "evaluation") -> list[Case]:
    """The first ``n`` scenarios of ``split`` of ``arm`` for ``task`` ("position" or "pose")."""
    cfg = cfg or load_config()
    base = suite_scenarios(cfg, arm, split)[:n]
    if len(base) < n:
        raise SuiteError(f"redundancy: {n} scenarios asked of {arm}, the suite's {split} split has "
                         f"{len(base)}")
    out = []
    for sc in base:
        q_ref = reference_posture(arm, sc.seed, fraction)
        q0, target, R = sc.q0, sc.target, None
        if task == "pose":
            p0, pt, Rt = _pose_draw(arm, sc.seed, arm_band(cfg["suite"]["arm"][arm], arm),
                                    cfg["suite"]["max_draws"])
            q0, target, R = tuple(map(float, p0)), tuple(map(float, pt)), tuple(map(tuple, Rt.tolist()))
        out.append(Case(arm, task, sc.index, sc.seed, tuple(q0), tuple(target), R,
                        tuple(map(float, q_ref)), sc.tol, sc.stop_test, sc.enforce_limits))
    return out
