"""The kernel's pose-task settings: the rotation rows' weight (``rot_weight``) against numpy's
weighted damped least-squares step, and the joint-limit trap test (``pose_held_joints``,
``pose_held_ratio``) against its rule recomputed from the trace of a run without it."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import methods
import models
from methods.kernel._jit import HELD_STRIKES
from methods.lm import W_N_DEFAULT
from methods.solve import DEFAULT_METHOD

pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
#: clamp on, the stall window past max_iter (never fires): the trap test alone ends attempts
BASE = "kernel-lm:w=0.1:clamp=true:pose_stall_window=40"
HELD = BASE + ":pose_held_joints=2:pose_held_ratio=0.9"


@pytest.fixture(scope="module")
def panda() -> models.Arm:
    return models.load_arm("panda")


def _configuration(arm: models.Arm, rng: np.random.Generator) -> np.ndarray:
    return arm.lower + (arm.upper - arm.lower) * rng.random(arm.dof)


@pytest.mark.parametrize("rho", [1.0, 0.5, 0.2])
def test_the_weighted_step_is_numpys_weighted_damped_least_squares(panda, rho):
    """One update from q0, limits off: dq = Gw^T (Gw Gw^T + lambda I)^-1 fw with Gw = W G,
    fw = W f, W = diag(1, 1, 1, rho, rho, rho), lambda = w fw'fw / 2 + w_n (Sugihara), from
    Pinocchio's Jacobian and log3."""
    rng = np.random.default_rng(21)
    W = np.diag([1.0, 1.0, 1.0, rho, rho, rho])
    steps = []
    for _ in range(20):
        q0, qt = _configuration(panda, rng), _configuration(panda, rng)
        T = panda.placement(qt)
        res = methods.solve(panda, T.translation, rotation=T.rotation, q0=q0, limits=False,
                            method=f"kernel-lm:w=0.1:rot_weight={rho}", max_iter=1, restarts=0)
        P = panda.placement(q0)
        f = W @ np.concatenate([T.translation - P.translation, pin.log3(T.rotation @ P.rotation.T)])
        G = W @ panda.frame_jacobian(q0)
        lam = 0.1 * 0.5 * f @ f + W_N_DEFAULT
        ref = G.T @ np.linalg.solve(G @ G.T + lam * np.eye(6), f)
        dq = res.trace_q[1] - res.trace_q[0]
        np.testing.assert_allclose(dq, ref, rtol=1e-9, atol=1e-12)
        steps.append(dq)
    if rho != 1.0:   # the weight changes the step (the test above can tell the difference)
        plain = methods.solve(panda, T.translation, rotation=T.rotation, q0=q0, limits=False,
                              method="kernel-lm:w=0.1", max_iter=1, restarts=0)
        assert np.abs(plain.trace_q[1] - plain.trace_q[0] - steps[-1]).max() > 1e-6


def _expected_end(arm: models.Arm, run: methods.IKResult, T: pin.SE3, ratio: float,
                  held_min: int) -> int | None:
    """The iterate at which the trap test ends the attempt, from the trace of a run without it:
    from iterate 1, a strike where at least held_min joints sit on a bound and the progress
    error hypot(||f_p||, ||f_w||) is not below ratio times the smallest before it; HELD_STRIKES
    strikes in a row end it (None: never; not at the iterate a converged run ends on, which
    meets the task)."""
    best, strikes = np.inf, 0
    last = len(run.trace_q) - 1
    for k, q in enumerate(run.trace_q):
        if k == last and run.converged:
            return None
        P = arm.placement(q)
        u = np.hypot(np.linalg.norm(T.translation - P.translation),
                     np.linalg.norm(pin.log3(T.rotation @ P.rotation.T)))
        held = int(np.sum((q == arm.lower) | (q == arm.upper)))
        if k >= 1 and u >= ratio * best and held >= held_min:
            strikes += 1
            if strikes >= HELD_STRIKES:
                return k
        else:
            strikes = 0
        best = min(best, u)
    return None


def test_the_trap_test_ends_an_attempt_where_its_rule_says(panda):
    """Attempt 0 without the test (one attempt), then with it and one restart: where the rule
    (recomputed with Pinocchio from the first run's trace) fires at iterate k, the second run
    spends k + 1 evaluations on attempt 0 and then runs attempt 1 from start 1 of its seed's
    stream as a single attempt would (the last attempt: the test never ends it); where attempt
    0 converges untouched, the second run is the first."""
    from methods.kernel.starts import start

    from methods.solve import _box

    lo, hi = _box(panda)
    rng = np.random.default_rng(4)
    fired = kept = 0
    for i in range(120):
        T = panda.placement(_configuration(panda, rng))
        q0 = _configuration(panda, rng)
        kw = dict(rotation=T.rotation, max_iter=30, seed=i)
        free = methods.solve(panda, T.translation, method=BASE, q0=q0, restarts=0, **kw)
        trapped = methods.solve(panda, T.translation, method=HELD, q0=q0, restarts=1, **kw)
        k = _expected_end(panda, free, T, 0.9, 2)
        if k is not None:
            second = methods.solve(panda, T.translation, method=HELD, q0=start(i, 1, lo, hi),
                                   restarts=0, **kw)
            assert trapped.counts.observations == k + 1 + second.counts.observations
            np.testing.assert_array_equal(trapped.trace_q, second.trace_q)
            assert trapped.status == second.status
            fired += 1
        elif free.converged:
            np.testing.assert_array_equal(trapped.trace_q, free.trace_q)
            assert trapped.converged and trapped.counts.observations == free.counts.observations
            kept += 1
        # the last attempt is never cut: a single attempt with the test is one without it
        alone = methods.solve(panda, T.translation, method=HELD, q0=q0, restarts=0, **kw)
        np.testing.assert_array_equal(alone.trace_q, free.trace_q)
    assert fired >= 10 and kept >= 10   # both branches exercised


def test_a_sliced_solve_with_the_pose_settings_is_one_call(panda):
    """The trap test's state (strikes, the smallest error) survives the slices: a pose batch
    under a time limit (slices of 64, 512, ... evaluations) gives the rows of one call."""
    rng = np.random.default_rng(9)
    Ts = [panda.placement(_configuration(panda, rng)) for _ in range(300)]
    P = np.array([T.translation for T in Ts])
    R = np.array([T.rotation for T in Ts])
    spec = DEFAULT_METHOD + ":pose_held_joints=2:pose_held_ratio=0.9:rot_weight=0.5"
    one = methods.solve_many(panda, P, rotations=R, seed=5, threads=1, method=spec)
    sliced = methods.solve_many(panda, P, rotations=R, seed=5, threads=1, time_limit=1e3, method=spec)
    np.testing.assert_array_equal(sliced.q, one.q)
    np.testing.assert_array_equal(sliced.observations, one.observations)
    np.testing.assert_array_equal(sliced.status, one.status)
    # the settings act: without them (the default) the same rows take more evaluations
    off = methods.solve_many(panda, P, rotations=R, seed=5, threads=1)
    assert off.observations.sum() > one.observations.sum()


def test_the_position_task_ignores_the_pose_settings(panda):
    rng = np.random.default_rng(2)
    for _ in range(20):
        p = panda.fk(_configuration(panda, rng))
        a = methods.solve(panda, p, seed=3, method=DEFAULT_METHOD + ":pose_held_joints=2:rot_weight=0.5")
        b = methods.solve(panda, p, seed=3)
        np.testing.assert_array_equal(a.q, b.q)
        assert a.counts == b.counts


@pytest.mark.parametrize("param,value", [("rot_weight", 0.0), ("rot_weight", -1.0),
                                         ("rot_weight", float("nan")), ("pose_held_ratio", 0.0),
                                         ("pose_held_ratio", 1.5), ("pose_held_joints", -1),
                                         ("pose_held_joints", 1.5)])
def test_bad_pose_settings_are_named_errors(param, value):
    with pytest.raises(methods.InvalidParameter, match=param):
        methods.get("kernel-lm", **{param: value})
