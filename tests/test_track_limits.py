"""Tracking within the limits where they bind: the lookahead formulation against pink and the
plain QP, the offline bound (study.tracking.bound) against the trackers and Pinocchio, the
noise-aware Broyden step."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest

import methods
import models
from methods import track as T
from methods.track.limits import Limits, violations
from models.perturbed import perturbed_arm
from study.tracking.bound import best_within_limits, fk_function

HAS_PINK = importlib.util.find_spec("pink") is not None


@pytest.fixture(scope="module")
def kinova() -> models.Arm:
    return models.load_arm("kinova")


@pytest.fixture(scope="module")
def kinova_circle(kinova):
    """The section's kinova circle (seed 1, 0.25 m/s, dt 1 ms, a_max 20): v_max binds on it."""
    path = T.circle(kinova, seed=1, speed=0.25)
    return path, {"dt": 1e-3, "a_max": 20.0}


def test_lookahead_keeps_the_limits_where_the_plain_qp_deviates(kinova, kinova_circle):
    path, kw = kinova_circle
    qp = methods.track(kinova, path, method="qp", **kw)
    la = methods.track(kinova, path, method="lookahead", **kw)
    assert qp.total_violations == 0 and la.total_violations == 0
    assert la.velocity_excess == 0.0
    # the minimum-norm QP lets joint 1 saturate and falls millimetres behind (about 2 mm); the
    # weights moved ahead of time keep the error at the micrometre level
    assert qp.max_error > 1e-3
    assert la.max_error < 1e-5 and la.max_error < qp.max_error / 100


@pytest.mark.skipif(not HAS_PINK, reason="pink (the peers extra) is not installed")
def test_lookahead_within_limits_beats_pink_which_exceeds_them(kinova, kinova_circle):
    from methods.track.pink_track import track_pink

    path, kw = kinova_circle
    pk = track_pink(kinova, path, **kw)
    la = methods.track(kinova, path, method="lookahead", **kw)
    assert pk.violations["velocity"] > 0 and pk.velocity_excess > 0     # pink exceeds v_max
    lim = Limits.of(kinova, kw["dt"], None, kw["a_max"])
    excess = np.max(np.abs(np.diff(pk.q, axis=0)) / (lim.v_max * kw["dt"])) - 1
    assert pk.velocity_excess == pytest.approx(excess, rel=1e-9)
    assert la.total_violations == 0
    assert la.max_error <= pk.max_error and la.rms_error <= pk.rms_error


@pytest.mark.parametrize("name", ["panda", "xarm7", "ur5", "kinova"])
def test_symbolic_fk_matches_pinocchio(name):
    arm = models.load_arm(name)
    fk = fk_function(arm)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = arm.random_configuration(rng)
        p, R = fk(q)
        T_ = arm.placement(q)
        assert np.allclose(np.asarray(p).ravel(), T_.translation, atol=1e-12)
        assert np.allclose(np.asarray(R).reshape(3, 3, order="F"), T_.rotation, atol=1e-12)


def test_offline_bound_within_limits_below_the_greedy_tracker(kinova):
    """A pose path on the 6-joint arm (no redundancy: the exact trajectory is unique) that asks
    joint 3 for 1.3 v_max: every tracker within the limits has an error; the bound keeps the
    limits (counted independently) with a max error below the per-tick QP's."""
    lim = Limits.of(kinova, 1e-3, None, 20.0)
    rng = np.random.default_rng(5)
    q_c = T.path._center(kinova, rng)
    dur = 0.15
    d = np.zeros(kinova.dof)
    d[2] = 1.3 * lim.v_max[2] * dur / T.path.PEAK       # the quintic's peak speed: 1.3 v_max

    def q_of_t(t):
        return q_c + T.path.quintic(t / dur)[:, None] * d

    path = T.joint_path(kinova, q_of_t, dur, pose=True)
    qp = methods.track(kinova, path, dt=1e-3, a_max=20.0, method="qp")
    assert qp.total_violations == 0 and qp.max_error > 1e-5
    b = best_within_limits(kinova, path, qp.q, dt=1e-3, a_max=20.0, rot_max=2 * qp.max_rot_error,
                           max_iter=200)
    assert violations(b.q, lim) == {"position": 0, "velocity": 0, "acceleration": 0}
    assert b.max_error < 0.9 * qp.max_error
    assert b.max_error > 1e-7                       # the exact trajectory is beyond v_max
    assert np.max(b.rot_error) <= 2 * qp.max_rot_error * (1 + 1e-6)


def test_broyden_per_tick_under_noise_stays_on_the_path():
    """sigma = 0.5 mm and a tick's motion of at most 0.25 mm: the secant update waits for a
    motion of 20 sigma (every update counted); the per-tick update diverged (about 78 mm)."""
    nominal = models.load_arm("panda")
    true = perturbed_arm(nominal, 1e-3, math.radians(0.2), seed=1)
    path = T.circle(nominal, seed=1, speed=0.5)
    system = methods.make_system(true, "broyden", noise=5e-4, seed=1, probe=0.02)
    res = methods.track(true, path, dt=2e-3, a_max=20.0, system=system, method="kernel:gain=0.1")
    assert res.status == "tracked" and res.total_violations == 0
    assert res.rms_error < 2e-3
    assert 0 < res.counts.secant_updates < res.ticks / 5


def test_default_kernel_follows_the_kinova_circle_within_the_limits(kinova, kinova_circle):
    """The exact box-constrained step (no look-ahead): tracked within the limits, to a tenth of
    a millimetre (the greedy clamp-and-re-solve step that never released a joint deviated by
    22.8 mm here), and within pink's error where pink exceeds v_max."""
    path, kw = kinova_circle
    plain = methods.track(kinova, path, **kw)
    assert plain.params["lookahead"] == 0
    assert plain.total_violations == 0 and plain.velocity_excess == 0.0
    assert plain.status == "tracked" and plain.max_error < 1e-4
    if HAS_PINK:
        from methods.track.pink_track import track_pink

        pk = track_pink(kinova, path, **kw)
        assert pk.total_violations > 0
        assert plain.max_error <= pk.max_error and plain.rms_error <= pk.rms_error


def test_compiled_lookahead_predicted_every_tenth_tick_keeps_the_limits(kinova, kinova_circle):
    """The look-ahead weights in the compiled tick, the demand predicted every 10th tick (the
    marks kept in between): limits kept; the weights did move (the run differs from the plain
    one, whose weights stay 1)."""
    path, kw = kinova_circle
    plain = methods.track(kinova, path, **kw)
    ahead = methods.track(kinova, path, method="kernel:lookahead=300:predict_every=10", **kw)
    assert ahead.params["predict_every"] == 10
    assert ahead.total_violations == 0 and ahead.velocity_excess == 0.0
    assert ahead.status == "tracked"
    assert np.max(np.abs(ahead.q - plain.q)) > 1e-3


def test_compiled_step_equals_the_qp_solved_tightly_on_the_kinova_circle(kinova, kinova_circle):
    """One step a tick (iters = 1) of the same problem, min ||G s - dx||^2 + lam ||s||^2 in the
    box: the compiled tick's active-set solve and OSQP to eps 1e-10 (an independent solver)
    give the same joint trajectory where the velocity limits bind, and the same error."""
    path, kw = kinova_circle
    k = methods.track(kinova, path, method="kernel:iters=1", **kw)
    q = methods.track(kinova, path, method="qp:lam=1e-6:eps_abs=1e-10:eps_rel=1e-10:solver_max_iter=100000",
                      **kw)
    assert k.total_violations == 0 and q.total_violations == 0
    assert np.max(np.abs(k.q - q.q)) < 1e-4
    assert k.max_error == pytest.approx(q.max_error, rel=0.02)
    assert k.rms_error == pytest.approx(q.rms_error, rel=0.02)


def test_default_kernel_on_a_noisy_broyden_plant_keeps_the_greedy_step():
    """On a plant the step comes from an estimated Jacobian and noisy readings: the greedy
    clamp there (the exact box minimiser fits the noise through the null space: on this
    seed the joints drift by 1.5 rad and the error reaches 16 mm, 3.6 mm RMS); the default
    stays on the circle within the limits."""
    nominal = models.load_arm("panda")
    true = perturbed_arm(nominal, 1e-3, math.radians(0.2), seed=2)
    path = T.circle(nominal, seed=2, speed=0.25)
    system = methods.make_system(true, "broyden", noise=5e-4, seed=2, probe=0.02)
    res = methods.track(true, path, dt=1e-3, a_max=20.0, system=system, method="kernel:gain=0.1")
    assert res.params["exact_on_plant"] is False
    assert res.status == "tracked" and res.total_violations == 0
    assert res.rms_error < 1e-3
    assert np.max(np.ptp(res.q, axis=0)) < 1.0
