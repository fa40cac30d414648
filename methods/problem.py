"""The IK problem and the stop rule (the paper's "evaluation function", STEP 4).

The stop rule tests f = r_d - g(q) (paper eq. 5) in a chosen norm against ``tol``.  The
paper does not state its threshold or norm; see ``stop_test`` for the counting convention
that reproduces its Table 1.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import linalg
from .errors import InvalidProblem

NORMS = {"2": 2, "inf": np.inf, "1": 1}
STOP_TESTS = ("before_step", "after_step")


def _integer(v: object) -> bool:
    """An int (numpy ints too), not a bool; a float such as 2.7 or 3.0 is not one."""
    return isinstance(v, (numbers.Integral, np.integer)) and not isinstance(v, (bool, np.bool_))


def _positive_real(v: object) -> bool:
    """A finite real number > 0 that is not a bool."""
    return (isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
            and math.isfinite(v) and v > 0)


def _real_array(name: str, value: object) -> np.ndarray:
    """``value`` as a float array; strings, bools, complex or object entries are refused."""
    if isinstance(value, (str, bytes)):
        raise InvalidProblem(f"{name} must be an array of real numbers, got the string {value!r}")
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as exc:   # ragged nesting
        raise InvalidProblem(f"{name} must be an array of real numbers, got {value!r}: {exc}") from exc
    if a.dtype.kind not in "iuf":
        raise InvalidProblem(
            f"{name} must be an array of real numbers, got {value!r} (dtype {a.dtype})")
    return np.array(a, dtype=float)


@dataclass(frozen=True)
class Problem:
    """Reach ``target`` from ``q0``; immutable once validated (``dataclasses.replace`` for a
    variant).

    Parameters
    ----------
    q0 : start configuration [rad], shape (n,)
    target : target end point r_d [m], shape (3,)
    tol : stop threshold on ||f|| [m]
    norm : "2", "inf" or "1"
    stop_test : "before_step" stops as soon as ||f(q_k)|| < tol, before any further step.
        "after_step" tests ||f(q_k)|| after the step q_k -> q_{k+1} computed from it has been
        taken, as a loop ``f = r_d - g(q); step; if ||f|| < tol: break`` does; it counts one
        step more.  The paper's Table 1 (823 / 823) is reproduced by "after_step" with the
        2-norm and tol = 0.04 m; "before_step" gives 822.
        Either way a result is ``converged`` only if the q it returns meets tol (and rot_tol):
        under "after_step" a step whose end point is above tol is followed by more steps, and
        a start that already meets tol is converged with 0 joint updates.
    max_iter : cap on joint updates; a method stops with status ``max_iter`` there.
    time_limit : wall-clock budget [s] of one solve (None: none); a loop that reaches it ends
        with status ``time_limit``.
    progress_window, progress_ratio : the no-progress test (K and rho, see
        :class:`methods.base.Progress`): with e_k the error after k joint updates and
        b_k = min(e_0..e_k), a run ends with status ``no_progress`` after update k >= K when
        b_k >= rho b_(k-K), i.e. the smallest error of the last K updates is not below rho
        times the smallest before them.  Defaults K = 100, rho = 0.999 (less than 0.1 %
        improvement in 100 updates): the paper's runs (Tables 1-2) never trigger it, an
        unreachable target ends within a few hundred updates.  ``progress_window=None``
        switches the test off.  For the pose task e is max(||p_d - p|| / tol,
        ||log(R_d R^T)|| / rot_tol) (unitless).
    enforce_limits : methods that support joint limits keep q within them.
    target_rotation : target orientation R_d of the end frame (3 x 3, world frame) for the
        ``pose`` task; None for the position task.
    rot_tol : stop threshold [rad] on the orientation error ||log(R_d R(q)^T)|| (pose task).
    secondary : a :class:`methods.secondary.Secondary` objective to minimise with the free
        joints (None: none).  The redundancy formulations (:mod:`methods.redundant`) use it;
        a start that meets tol is then not returned at once (the secondary phase still runs).
        :meth:`check_start` checks it against the arm (q_ref's length and limits).
    """

    q0: np.ndarray
    target: np.ndarray
    tol: float = 1e-4
    norm: str = "2"
    stop_test: str = "before_step"
    max_iter: int = 5000
    enforce_limits: bool = False
    target_rotation: np.ndarray | None = None
    rot_tol: float = 1e-3
    time_limit: float | None = None
    progress_window: int | None = 100
    progress_ratio: float = 0.999
    secondary: Any = None

    def __post_init__(self) -> None:
        def fix(name: str, value: object) -> None:   # normalise a field of the frozen object
            object.__setattr__(self, name, value)

        if self.target_rotation is not None:
            R = _real_array("target_rotation", self.target_rotation)
            if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not np.allclose(
                    linalg.matmul(R.T, R), np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
                raise InvalidProblem(f"target_rotation must be a 3 x 3 rotation matrix, got {R}")
            R.flags.writeable = False
            fix("target_rotation", R)
        for name in ("q0", "target"):
            v = _real_array(name, getattr(self, name))
            if v.ndim != 1:
                raise InvalidProblem(f"{name} must be a vector, got shape {v.shape}")
            if not np.all(np.isfinite(v)):
                raise InvalidProblem(f"{name} has non-finite entries: {v}")
            v.flags.writeable = False
            fix(name, v)
        if self.target.shape != (3,):
            raise InvalidProblem(f"target must have 3 entries, got shape {self.target.shape}")
        for name, valid in (("norm", NORMS), ("stop_test", STOP_TESTS)):
            v = getattr(self, name)
            if not isinstance(v, str) or v not in valid:
                raise InvalidProblem(f"{name} {v!r} is not one of {sorted(valid)}")
        for name in ("tol", "rot_tol"):
            if not _positive_real(getattr(self, name)):
                raise InvalidProblem(f"{name} must be a positive number, got {getattr(self, name)!r}")
        if self.time_limit is not None and not _positive_real(self.time_limit):
            raise InvalidProblem(
                f"time_limit must be None or a positive number of seconds, got {self.time_limit!r}")
        for name in ("max_iter", "progress_window"):
            v = getattr(self, name)
            if v is None and name == "progress_window":
                continue
            if not (_integer(v) and v >= 1):
                raise InvalidProblem(f"{name} must be an integer >= 1, got {v!r}")
            fix(name, int(v))
        if not (_positive_real(self.progress_ratio) and self.progress_ratio <= 1):
            raise InvalidProblem(f"progress_ratio must be a number in (0, 1], got {self.progress_ratio!r}")
        if not isinstance(self.enforce_limits, (bool, np.bool_)):
            raise InvalidProblem(f"enforce_limits must be True or False, got {self.enforce_limits!r}")
        fix("enforce_limits", bool(self.enforce_limits))
        if self.secondary is not None:
            from .secondary import Secondary
            if not isinstance(self.secondary, Secondary):
                raise InvalidProblem(f"secondary must be a methods.secondary.Secondary or None, "
                                     f"got {type(self.secondary).__name__}")

    def met(self, e: float, e_before: float | None) -> bool:
        """The stop rule on the position error e = ||f(q_k)|| (the q that would be returned).

        "before_step": e < tol.  "after_step": e < tol and, unless q_k is the start
        (``e_before`` None), also ||f(q_(k-1))|| = ``e_before`` < tol: the step taken from a
        point within tol is counted, and the point it reaches must be within tol too.
        """
        if e >= self.tol:
            return False
        return self.stop_test == "before_step" or e_before is None or e_before < self.tol

    def error_norm(self, f: np.ndarray) -> float:
        """||f|| in the problem's norm."""
        if self.norm == "2":
            return linalg.norm(f)
        return float(np.linalg.norm(f, NORMS[self.norm]))

    def check_start(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """With limits enforced, a start outside them is an error naming the joints."""
        if self.q0.shape != lower.shape:
            raise InvalidProblem(f"q0 has {self.q0.size} entries, the arm has {lower.size} joints")
        if self.secondary is not None:
            self.secondary.check(lower, upper)
        if self.enforce_limits:
            outside = (self.q0 < lower - 1e-12) | (self.q0 > upper + 1e-12)
            if outside.any():
                bad = np.flatnonzero(outside)
                j = int(bad[0])
                raise InvalidProblem(
                    f"start q0 is outside the joint limits at joint index(es) {bad.tolist()}: "
                    f"q0[{j}] = {self.q0[j]:.6g} not in [{lower[j]:.6g}, {upper[j]:.6g}]"
                )
