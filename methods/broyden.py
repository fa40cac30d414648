"""A Jacobian source for the unknown system: finite differences once, then Broyden updates."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from models import Plant

from . import linalg
from .base import joint_step
from .errors import InvalidParameter
from .system import UnknownSystem


class BroydenSystem(UnknownSystem):
    """The unknown system (a :class:`models.Plant`) with a rank-one secant Jacobian estimate.

    The first :meth:`jacobian` call estimates dg/dq by finite differences as
    :class:`UnknownSystem` does (paper eq. 14-18: one Jacobian update and n probe
    observations, ``probe`` d [rad], ``scheme`` "forward" or "central").  Every later call
    at (q, r) makes Broyden's "good" rank-one correction from the previous call's (q', r'):

        G <- G + (dr - G dq) dq^T / (dq^T dq),   dq = q - q',  dr = r - r',

    (dq of a continuous joint wrapped into [-pi, pi), :func:`methods.base.joint_step`),

    which makes no observation (when ``r`` is passed) and no analytic evaluation; it is
    counted in ``counts.secant_updates``, not in ``jacobian_updates``.  (dq = 0 leaves G
    unchanged and still counts as one secant update.)  ``refresh = k`` re-estimates by
    finite differences on every k-th call (calls 1, k+1, 2k+1, ...); None never refreshes.
    So every call is exactly one Jacobian update or one secant update.

    A method sees it as any other :class:`System`; ``reset_counts`` (called at the start of
    every solve) also forgets the held estimate.

    Pose task: :meth:`pose_jacobian` holds a 6 x n estimate the same way, the secant step
    using dr = [p - p'; log(R R'^T)] (world frame) from the poses observed at q and q'.
    Noise, ``repeats`` and the stop rule under noise: see :class:`methods.system.PlantSystem`.
    """

    kind = "broyden"

    def __init__(self, plant: Plant, probe: float = 1e-6, scheme: str = "forward",
                 refresh: int | None = None, repeats: int = 1):
        super().__init__(plant, probe, scheme, repeats)
        if refresh is not None and not (isinstance(refresh, (int, np.integer)) and refresh >= 1):
            raise InvalidParameter(f"refresh must be None or an integer >= 1, got {refresh!r}")
        self.refresh = None if refresh is None else int(refresh)
        self._forget()

    def _forget(self) -> None:
        self._G: np.ndarray | None = None
        self._q: np.ndarray | None = None
        self._r: np.ndarray | None = None
        self._calls = 0
        self._pose_state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self._pose_calls = 0

    def reset_counts(self) -> None:
        super().reset_counts()
        self._forget()

    def jacobian(self, q: np.ndarray, r: np.ndarray | None = None) -> np.ndarray:
        """dg/dq estimate at q: finite differences (counted as a Jacobian update with its
        observations) on the first call and on refresh calls, else a secant update."""
        q = np.array(q, float)
        fd = self._G is None or (self.refresh is not None and self._calls % self.refresh == 0)
        self._calls += 1
        if r is None:  # forward differences use g(q); the next secant needs it anyway
            r = self.observe(q)
        r = np.array(r, float)
        if fd:
            self.counts.jacobian_updates += 1
            G = self._jacobian(q, r)
            self.last_jacobian = "jacobian"
        else:
            G = self.secant_update(self._G, joint_step(self._q, q, self.continuous), r - self._r)
            self.last_jacobian = "secant"
        self._G, self._q, self._r = G, q, r
        return G.copy()

    def renew_jacobian(self, q: np.ndarray, r: np.ndarray | None = None) -> np.ndarray:
        """A fresh estimate at q by finite differences (one Jacobian update and its probe
        observations), whatever ``refresh`` says; later :meth:`jacobian` calls correct it by
        secant updates from here (the refresh cycle is not restarted)."""
        q = np.array(q, float)
        self._calls += 1
        if r is None:
            r = self.observe(q)
        r = np.array(r, float)
        self.counts.jacobian_updates += 1
        G = self._jacobian(q, r)
        self.last_jacobian = "jacobian"
        self._G, self._q, self._r = G, q, r
        return G.copy()

    def pose_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6 x n pose Jacobian estimate at q: finite differences (a Jacobian update) on the
        first and refresh calls, else a secant update from the last call's pose."""
        q = np.array(q, float)
        st = self._pose_state
        fd = st is None or (self.refresh is not None and self._pose_calls % self.refresh == 0)
        self._pose_calls += 1
        p, R = self._pose_at(q)
        if fd:
            self.counts.jacobian_updates += 1
            G = self._pose_jacobian(q)
            self.last_jacobian = "jacobian"
        else:
            Gp, qp, pp, Rp = st
            dr = np.concatenate([p - pp, pin.log3(linalg.matmul(R, Rp.T))])
            G = self.secant_update(Gp, joint_step(qp, q, self.continuous), dr)
            self.last_jacobian = "secant"
        self._pose_state = (G, q, p, R)
        return G.copy()
