"""The receding-horizon tracker (methods.track.mpc): its plan's algebra, the limits on random
paths, leading where a joint must saturate (against the per-tick QP and pink), named errors."""

from __future__ import annotations

import importlib.util
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import methods
import models
from methods import track as T
from methods.errors import InvalidParameter, MethodUnavailable, UnknownParameter, UnsupportedTask
from methods.track.limits import model_velocity_limits
from methods.track.mpc import interpolation, nodes, sums
from models.perturbed import perturbed_arm

HAS_DAQP = importlib.util.find_spec("daqp") is not None
HAS_PINK = importlib.util.find_spec("pink") is not None
needs_daqp = pytest.mark.skipif(not HAS_DAQP, reason="daqp (the peers extra) is not installed")


@pytest.fixture(scope="module")
def kinova() -> models.Arm:
    return models.load_arm("kinova")


@pytest.mark.parametrize("horizon, block", [(300, 40), (10, 3), (7, 7), (2, 1), (45, 20)])
def test_plan_positions_are_the_sums_of_the_interpolated_steps(horizon, block):
    """S u (the nodes' positions) against the steps of every tick summed one by one."""
    j = nodes(horizon, block)
    assert j[0] == 0 and j[-1] == horizon and np.all(np.diff(j) > 0)
    assert j[1] == 1                          # the first step is a node: the tick's own box
    W = interpolation(j)
    rng = np.random.default_rng(horizon)
    u = rng.normal(size=j.size)
    steps = np.empty(horizon)
    for t in range(horizon):                  # s_{k+t}: linear between the nodes around t
        b = int(np.searchsorted(j, t, side="right") - 1)
        a = (t - j[b]) / (j[b + 1] - j[b])
        steps[t] = (1 - a) * u[b] + a * u[b + 1]
    assert np.allclose(W @ u, steps, rtol=0, atol=1e-12)
    q = np.concatenate([[0.0], np.cumsum(steps)])
    assert np.allclose(sums(j) @ u, q[j[1:]], rtol=0, atol=1e-12)


@needs_daqp
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), v=st.floats(0.05, 3.0), a=st.floats(0.5, 50.0),
       speed=st.floats(0.05, 2.0), horizon=st.integers(2, 300), block=st.integers(1, 60))
def test_mpc_keeps_the_limits_on_random_paths(seed, v, a, speed, horizon, block):
    arm = models.load_arm("panda")
    gen = list(T.GENERATORS.values())[seed % 4]
    path = gen(arm, seed=seed, speed=speed, samples_dt=5e-3)
    path = T.Path(path.times[:40], path.positions[:40],
                  None if path.rotations is None else path.rotations[:40], q0=path.q0)
    block = min(max(block, -(-horizon // 60)), horizon)     # at most 60 + 6 nodes
    method = f"mpc:horizon={horizon}:block={block}"
    res = methods.track(arm, path, dt=5e-3, v_max=v, a_max=a, method=method)
    assert res.status in ("tracked", "deviated", "out_of_reach"), res.message
    assert res.violations == {"position": 0, "velocity": 0, "acceleration": 0}, res.violations
    assert np.isfinite(res.q).all()
    # independent of the counter: the joint velocities and accelerations themselves
    assert np.all(np.abs(res.dq) <= v * (1 + 1e-9) + 1e-9)
    assert np.all(np.abs(np.diff(res.dq, axis=0)) <= a * 5e-3 * (1 + 1e-9) + 1e-9)


def _saturating_pose_path(arm: models.Arm, ratio: float = 1.1, duration: float = 0.5) -> T.Path:
    """g(q(t)), q(t) = q_c + c s(t) e_3 (quintic s), the peak of joint 3's velocity ``ratio``
    times its v_max: the arm cannot follow it within the limits, and on a 6-joint arm a pose
    leaves no redundancy to move the motion to."""
    q_c = T.path._center(arm, np.random.default_rng(3))
    e = np.zeros(arm.dof)
    e[2] = 1.0
    amp = ratio * model_velocity_limits(arm)[2] * duration / T.path.PEAK

    def q_of_t(t: np.ndarray) -> np.ndarray:
        return q_c + amp * T.path.quintic(t / duration)[:, None] * e

    return T.joint_path(arm, q_of_t, duration, pose=True)


@needs_daqp
def test_mpc_leads_where_a_joint_must_saturate(kinova):
    path = _saturating_pose_path(kinova)
    kw = {"dt": 1e-3, "a_max": 20.0}
    qp = methods.track(kinova, path, method="qp", **kw)
    mpc = methods.track(kinova, path, method="mpc", **kw)
    assert qp.total_violations == 0 and mpc.total_violations == 0
    assert mpc.velocity_excess == 0.0
    # the per-tick QP lags behind once joint 3 saturates (about 0.75 mm); the plan moves the
    # joint early, so the error before the saturation and the lag after it share the max
    assert qp.max_error > 1e-4
    assert mpc.max_error < 0.7 * qp.max_error and mpc.rms_error < qp.rms_error
    assert np.max(mpc.rot_error) <= np.max(qp.rot_error)
    # it leads: ahead of the saturation the plan is already off the path, the QP is not
    k = int(np.argmax(qp.error))
    early = slice(0, max(k - 100, 1))
    assert np.max(mpc.error[early]) > 10 * np.max(qp.error[early])


@needs_daqp
def test_mpc_follows_a_path_within_the_limits_exactly(kinova):
    """Where nothing binds, the plan is the path: a slow joint path to a tight tolerance."""
    path = _saturating_pose_path(kinova, ratio=0.3)
    res = methods.track(kinova, path, dt=1e-3, a_max=20.0, method="mpc")
    assert res.status == "tracked" and res.total_violations == 0
    assert res.max_error < 1e-7 and np.max(res.rot_error) < 1e-6


@needs_daqp
@pytest.mark.skipif(not HAS_PINK, reason="pink (the peers extra) is not installed")
def test_mpc_within_the_limits_below_pink_on_the_kinova_pose(kinova):
    """The section's kinova pose path (seed 1; mpc's parameters were chosen on other seeds):
    pink exceeds v_max on it, mpc keeps the limits at about half pink's error."""
    from methods.track.pink_track import track_pink

    path = T.GENERATORS["pose"](kinova, seed=1)
    kw = {"dt": 1e-3, "a_max": 20.0}
    pk = track_pink(kinova, path, **kw)
    mpc = methods.track(kinova, path, method="mpc", **kw)
    assert pk.violations["velocity"] > 0
    assert mpc.total_violations == 0
    assert mpc.max_error <= pk.max_error and mpc.rms_error <= pk.rms_error
    assert np.max(mpc.rot_error) <= np.max(pk.rot_error)


@pytest.mark.parametrize("spec, match", [
    ("mpc:horizon=0", "horizon"), ("mpc:horizon=2.5", "horizon"), ("mpc:block=0", "block"),
    ("mpc:horizon=10:block=20", "block"), ("mpc:w_rot=0", "w_rot"), ("mpc:smooth=-1", "smooth"),
    ("mpc:smooth=nan", "smooth"), ("mpc:warmup=-1", "warmup"),
    ("mpc:horizon=1000:block=5", "nodes"), ("mpc:solver_max_iter=0", "solver_max_iter"),
])
def test_bad_parameters_are_named_errors(spec, match):
    with pytest.raises(InvalidParameter, match=match):
        T.make(spec)


def test_unknown_parameter_and_systems_other_than_the_known_one(kinova):
    with pytest.raises(UnknownParameter, match="bogus"):
        T.make("mpc:bogus=1")
    path = _saturating_pose_path(kinova, ratio=0.3)
    true = perturbed_arm(kinova, 1e-3, math.radians(0.2), seed=1)
    system = methods.make_system(true, "nominal", model=kinova)
    err = UnsupportedTask if HAS_DAQP else MethodUnavailable
    with pytest.raises(err, match="mpc"):
        methods.track(true, path, dt=1e-3, system=system, method="mpc")


@needs_daqp
def test_the_plans_model_evaluations_are_counted(kinova):
    """Each tick observes q_k once (the loop) and the model at the plan's B nodes (g and J),
    the first tick ``warmup`` more times."""
    path = _saturating_pose_path(kinova, ratio=0.3, duration=0.05)
    res = methods.track(kinova, path, dt=1e-3, a_max=20.0, method="mpc:horizon=30:block=10:warmup=3")
    K = res.q.shape[0] - 1
    B = nodes(30, 10).size - 1
    assert res.counts.observations == K + B * (K + 3)
    assert res.counts.jacobian_updates == B * (K + 3)
    assert res.counts.solver_calls >= K + 3
