"""The kernel's polish option: within 100 x tol of the target the undamped Newton step."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import methods
import models

pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
BASE = "kernel-lm:w=0.1:clamp=true"


def _poses(arm: models.Arm, count: int, seed: int) -> list[pin.SE3]:
    rng = np.random.default_rng(seed)
    return [arm.placement(arm.lower + (arm.upper - arm.lower) * rng.random(arm.dof)) for _ in range(count)]


def _near_miss(res, tol: float, rot_tol: float) -> bool:
    return not res.converged and res.error < 100 * tol and res.rot_error < 100 * rot_tol


@pytest.mark.parametrize("name", ["panda", "kinova"])
def test_polish_solves_tight_pose_targets_at_least_as_often(name):
    """Single attempts at tol 1e-6 m: the damped step leaves attempts stalled a few tol short
    (near misses); the polished ones converge at least as often and stall short less often."""
    arm = models.load_arm(name)
    plain = polished = near_plain = near_polished = 0
    for i, T in enumerate(_poses(arm, 40, 11)):
        kw = dict(rotation=T.rotation, tol=1e-6, rot_tol=1e-3, restarts=0, seed=i)
        a = methods.solve(arm, T.translation, method=BASE, **kw)
        b = methods.solve(arm, T.translation, method=BASE + ":polish=true", **kw)
        plain += a.converged
        polished += b.converged
        near_plain += _near_miss(a, 1e-6, 1e-3)
        near_polished += _near_miss(b, 1e-6, 1e-3)
        if b.converged:   # independent check by Pinocchio
            P = arm.placement(b.q)
            assert np.linalg.norm(P.translation - T.translation) < 1e-6
            assert np.linalg.norm(pin.log3(T.rotation @ P.rotation.T)) < 1e-3
            assert arm.within_limits(b.q, 1e-9)
        assert b.counts.joint_updates <= 30   # within max_iter: polish takes no extra updates
    assert polished >= plain
    assert near_polished <= near_plain


def test_polish_is_a_checked_boolean():
    with pytest.raises(methods.InvalidParameter, match="polish"):
        methods.get("kernel-lm", polish=1)
    assert methods.get("kernel-lm", polish=True).polish is True
