"""What :func:`methods.track.track` returns: the followed trajectory, errors, limits, timing."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..system import Counts
from .limits import REL_SLACK

#: statuses of a tracking run
TRACKED = "tracked"            # every tick within tol (and rot_tol)
DEVIATED = "deviated"          # some tick beyond tol, every desired point within reach
OUT_OF_REACH = "out_of_reach"  # beyond tol where the path leaves the arm's reach
DIVERGED = "diverged"          # a non-finite step or observation: the run stopped there
SOLVER_FAILED = "solver_failed"  # a per-tick solver failed: the run stopped there
STATUSES = (TRACKED, DEVIATED, OUT_OF_REACH, DIVERGED, SOLVER_FAILED)


@dataclass
class TrackResult:
    """A tracking run, tick k = 0 .. K at t_k = t_0 + k dt (k = 0 the start, at rest).

    ``q``, ``dq`` (K+1) x n: configuration and joint velocity (q_k - q_{k-1}) / dt [rad/s]
    (dq_0 = 0); ``desired``, ``position`` (K+1) x 3: desired and followed end position (the
    true arm's, never counted as an observation); ``error`` ||desired - position|| [m];
    ``rot_error`` the angle of R_d R^T [rad] for a pose path (None otherwise);
    ``violations`` (tick, joint) pairs beyond the position, velocity and acceleration limits;
    ``tick_time`` K seconds per tick (the whole per-tick call, timed from Python);
    ``counts`` the system's counts (observations, Jacobian and secant updates, solver calls).
    A run that stopped early (``diverged``, ``solver_failed``) holds the ticks done.
    """

    method: str
    system: str
    arm: str
    path: str
    dt: float
    status: str
    message: str
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    desired: np.ndarray
    position: np.ndarray
    error: np.ndarray
    rot_error: np.ndarray | None
    violations: dict[str, int]
    tick_time: np.ndarray
    counts: Counts
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def ticks(self) -> int:
        """Ticks made (steps taken)."""
        return int(self.q.shape[0] - 1)

    @property
    def max_error(self) -> float:
        return float(np.max(self.error))

    @property
    def rms_error(self) -> float:
        return float(np.sqrt(np.mean(self.error ** 2)))

    @property
    def max_rot_error(self) -> float | None:
        return None if self.rot_error is None else float(np.max(self.rot_error))

    @property
    def rms_rot_error(self) -> float | None:
        return None if self.rot_error is None else float(np.sqrt(np.mean(self.rot_error ** 2)))

    @property
    def total_violations(self) -> int:
        return int(sum(self.violations.values()))

    @property
    def velocity_excess(self) -> float:
        """How far the run exceeds v_max: max over ticks and joints of |dq| / v_max - 1 (0 when
        every joint keeps its velocity limit; nan without v_max in ``params``)."""
        vm = self.params.get("v_max")
        if vm is None or self.dq.shape[0] < 2:
            return float("nan") if vm is None else 0.0
        vm = np.asarray(vm, float)
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(np.isfinite(vm), np.abs(self.dq[1:]) / vm, 0.0)
        excess = float(np.nanmax(r)) - 1.0
        return excess if excess > REL_SLACK else 0.0     # the violation count's slack

    def tick_percentile(self, p: float) -> float:
        """The p-th percentile of the per-tick time [s] (nan without ticks)."""
        return float(np.percentile(self.tick_time, p)) if self.tick_time.size else float("nan")

    @property
    def smoothness(self) -> float:
        """RMS of the joint accelerations ||dq_k - dq_{k-1}|| / dt [rad/s^2] (lower: smoother)."""
        if self.dq.shape[0] < 2:
            return 0.0
        a = np.diff(self.dq, axis=0) / self.dt
        return float(np.sqrt(np.mean(np.sum(a * a, axis=1))))

    def summary(self) -> dict[str, Any]:
        """One table row: errors [mm, deg], violations, tick time [us], smoothness, counts."""
        row = {
            "status": self.status, "ticks": self.ticks,
            "rms_mm": 1e3 * self.rms_error, "max_mm": 1e3 * self.max_error,
            "rms_rot_deg": (np.nan if self.rot_error is None else np.degrees(self.rms_rot_error)),
            "max_rot_deg": (np.nan if self.rot_error is None else np.degrees(self.max_rot_error)),
            "viol_position": self.violations["position"],
            "viol_velocity": self.violations["velocity"],
            "viol_acceleration": self.violations["acceleration"],
            "v_excess_pct": 100.0 * self.velocity_excess,
            "tick_median_us": 1e6 * self.tick_percentile(50),
            "tick_p99_us": 1e6 * self.tick_percentile(99),
            "accel_rms": self.smoothness,
        }
        row.update({f"n_{k}": v for k, v in self.counts.as_dict().items()
                    if k in ("observations", "jacobian_updates", "secant_updates", "solver_calls")})
        return row
