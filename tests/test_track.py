"""methods.track: exact following, limits never exceeded, beyond reach, named errors, closed loops."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import methods
import models
from methods import track as T
from methods.errors import InvalidParameter, InvalidProblem, UnknownParameter
from methods.track import compiled
from models.perturbed import perturbed_arm

needs_kernel = pytest.mark.skipif(bool(compiled.UNAVAILABLE), reason=compiled.UNAVAILABLE or "")


@pytest.fixture(scope="module")
def panda() -> models.Arm:
    return models.load_arm("panda")


def _joint_path(arm: models.Arm, pose: bool, duration: float = 0.4) -> T.Path:
    """g(q(t)) for q(t) = q_c + 0.3 s(t) d (quintic s): the arm can follow it exactly."""
    rng = np.random.default_rng(5)
    q_c = T.path._center(arm, rng)
    d = rng.uniform(-1, 1, arm.dof)

    def q_of_t(t: np.ndarray) -> np.ndarray:
        return q_c + 0.3 * T.path.quintic(t / duration)[:, None] * d

    return T.joint_path(arm, q_of_t, duration, pose=pose)


def test_callable_package(panda):
    assert callable(methods.track) and methods.track.track is T.track
    assert set(T.formulations()) >= {"pinv", "dls", "qp", "corridor", "kernel"}


@needs_kernel
@pytest.mark.parametrize("pose", [False, True])
def test_exact_path_followed_to_1e9(panda, pose):
    path = _joint_path(panda, pose)
    res = methods.track(panda, path, dt=1e-3)   # the compiled kernel (default)
    assert res.method == "kernel" and res.status == "tracked"
    assert res.max_error < 1e-9          # measured by Pinocchio, not by the compiled FK
    if pose:
        assert res.max_rot_error < 1e-9
    assert res.total_violations == 0
    assert res.counts.observations > res.ticks   # the corrector's FK evaluations counted


def test_generators_start_on_the_path_and_python_formulations_follow(panda):
    for name, gen in T.GENERATORS.items():
        path = gen(panda, seed=2, speed=0.5) if name != "pose" else gen(panda, seed=2)
        start = panda.placement(path.q0)
        assert np.allclose(start.translation, path.positions[0], atol=1e-12)
        assert np.allclose(path.sample(path.times[:3])[0], path.positions[:3], atol=1e-12)
    path = T.circle(panda, seed=2, speed=0.4)
    for m in ("pinv", "dls", "qp", "corridor"):
        res = methods.track(panda, path, dt=2e-3, method=m, a_max=50.0)
        assert res.status == "tracked", (m, res.message)
        assert res.total_violations == 0 and res.max_error < 1e-4, m


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), v=st.floats(0.05, 3.0), a=st.floats(0.5, 50.0),
       speed=st.floats(0.05, 2.0), method=st.sampled_from(["kernel", "pinv", "dls", "qp", "corridor"]))
def test_limits_never_exceeded(seed, v, a, speed, method):
    if method == "kernel" and compiled.UNAVAILABLE:
        return
    arm = models.load_arm("panda")
    gen = list(T.GENERATORS.values())[seed % 4]
    path = gen(arm, seed=seed, speed=speed, samples_dt=5e-3)
    path = T.Path(path.times[:60], path.positions[:60],
                  None if path.rotations is None else path.rotations[:60], q0=path.q0)
    res = methods.track(arm, path, dt=5e-3, v_max=v, a_max=a, method=method)
    assert res.violations == {"position": 0, "velocity": 0, "acceleration": 0}, res.violations
    # independent of the counter: the joint velocities and accelerations themselves
    assert np.all(np.abs(res.dq) <= v * (1 + 1e-9) + 1e-9)
    assert np.all(np.abs(np.diff(res.dq, axis=0)) <= a * 5e-3 * (1 + 1e-9) + 1e-9)


def test_position_limit_with_braking(panda):
    """A path that pushes a joint into its limit: the joint stops at it, within a_max."""
    q0 = 0.5 * (panda.lower + panda.upper)
    q0[0] = panda.upper[0] - 0.02
    def q_of_t(t):
        return q0 + np.outer(t, np.eye(panda.dof)[0]) * 1.0   # 1 rad/s into the limit
    path = T.joint_path(panda, q_of_t, 0.3)
    for m in ("kernel", "pinv", "qp")[bool(compiled.UNAVAILABLE):]:
        res = methods.track(panda, path, dt=1e-3, a_max=10.0, method=m)
        assert res.total_violations == 0, (m, res.violations)
        assert res.q[:, 0].max() <= panda.upper[0] + 1e-12


def test_beyond_reach_is_a_status_not_a_violation(panda):
    q_c = 0.5 * (panda.lower + panda.upper)
    p0 = panda.fk(q_c)
    far = p0 + np.array([3.0 * panda.reach, 0.0, 0.0])
    t = np.linspace(0.0, 1.0, 101)
    path = T.Path(t, p0 + np.outer(t, far - p0), q0=q_c)
    for m in ("kernel", "pinv")[bool(compiled.UNAVAILABLE):]:
        res = methods.track(panda, path, dt=1e-2, method=m)
        assert res.status == "out_of_reach", res.status
        assert "reach" in res.message and res.total_violations == 0
        assert np.isfinite(res.q).all()


def test_named_errors(panda):
    path = T.circle(panda, seed=0)
    for dt in (0.0, -1e-3, float("nan"), 1e3, "x"):
        with pytest.raises(T.InvalidTimeStep, match="dt"):
            methods.track(panda, path, dt=dt)
    with pytest.raises(T.InvalidLimits, match="v_max has 3 entries.*7 joints"):
        methods.track(panda, path, dt=1e-3, v_max=[1.0, 1.0, 1.0])
    with pytest.raises(T.InvalidLimits, match="a_max of joint 'panda_joint2'"):
        methods.track(panda, path, dt=1e-3, a_max=[1.0, -1.0, 1, 1, 1, 1, 1])
    with pytest.raises(T.InvalidPath, match="strictly increasing.*times\\[2\\]"):
        T.Path(np.array([0.0, 0.1, 0.1, 0.3]), np.zeros((4, 3)))
    with pytest.raises(T.InvalidPath, match="positions has shape"):
        methods.track(panda, (np.array([0.0, 1.0]), np.zeros((2, 2))), dt=0.1)
    with pytest.raises(T.InvalidPath, match="rotations\\[1\\] is not a rotation"):
        T.Path(np.array([0.0, 1.0]), np.zeros((2, 3)), np.stack([np.eye(3), 2 * np.eye(3)]))
    with pytest.raises(T.UnknownFormulation, match="registered"):
        methods.track(panda, path, dt=1e-3, method="nope")
    with pytest.raises(UnknownParameter):
        methods.track(panda, path, dt=1e-3, method="kernel:bogus=1")
    with pytest.raises(InvalidParameter, match="gain"):
        methods.track(panda, path, dt=1e-3, method="pinv:gain=2")
    with pytest.raises(InvalidProblem, match="q0 of joint"):
        methods.track(panda, path, dt=1e-3, q0=panda.upper + 1.0)


def test_default_without_numba_falls_back_with_a_warning(panda, monkeypatch):
    monkeypatch.setattr(compiled, "UNAVAILABLE", "numba disabled for the test")
    path = T.circle(panda, seed=0, speed=1.0)
    with pytest.warns(RuntimeWarning, match="unavailable.*'pinv'"):
        res = methods.track(panda, path, dt=5e-3, a_max=50.0)
    assert res.method == "pinv"
    with pytest.raises(methods.MethodUnavailable, match="numba disabled for the test"):
        methods.track(panda, path, dt=5e-3, method="kernel")


def test_tuple_path_without_q0_starts_by_ik(panda):
    q_c = 0.5 * (panda.lower + panda.upper)
    p0 = panda.fk(q_c)
    t = np.linspace(0.0, 0.2, 21)
    res = methods.track(panda, (t, p0 + np.outer(t, [0.05, 0.0, 0.0])), dt=1e-2)
    assert res.status == "tracked" and res.error[0] < 1e-8


@needs_kernel
def test_closed_loop_nominal_and_unknown_counted(panda):
    """sigma = 0.5 mm; nominal model off by 1 mm / 0.2 deg: RMS <= 2 mm (nominal) and <= 5 mm
    (unknown, Kalman estimate); every observation counted."""
    true = perturbed_arm(panda, 1e-3, np.radians(0.2), seed=3)
    path = T.circle(panda, seed=1, speed=0.5)
    sys_n = methods.make_system(true, "nominal", model=panda, noise=5e-4, seed=0)
    res = methods.track(true, path, dt=1e-3, a_max=20.0, method="kernel:gain=0.1", system=sys_n)
    assert res.rms_error <= 2e-3 and res.total_violations == 0
    assert res.counts.observations == res.ticks and res.counts.jacobian_updates == res.ticks
    sys_u = methods.make_system(true, "unknown", noise=5e-4, seed=0, probe=0.02)
    res = methods.track(true, path, dt=1e-3, a_max=20.0, method="kernel:gain=0.1", system=sys_u,
                        refresh=500)
    refreshes = -(-res.ticks // 500)
    assert res.rms_error <= 5e-3 and res.total_violations == 0
    assert res.counts.jacobian_updates == refreshes
    assert res.counts.observations == res.ticks + panda.dof * refreshes   # forward differences
    assert res.counts.secant_updates == res.ticks - refreshes


@needs_kernel
def test_kernel_error_not_above_pink(panda):
    pytest.importorskip("pink")
    from methods.track.pink_track import track_pink

    path = T.figure_eight(panda, seed=4, speed=0.5)
    ours = methods.track(panda, path, dt=1e-3, a_max=20.0)
    pink = track_pink(panda, path, dt=1e-3, a_max=20.0)
    assert pink.total_violations == 0 and ours.total_violations == 0
    assert ours.max_error <= pink.max_error and ours.rms_error <= pink.rms_error


@needs_kernel
def test_pose_closed_loop_on_the_unknown_system(panda):
    """A pose path on the unknown system (noise-free plant of a perturbed panda): the online
    estimate (finite differences every 100 ticks, Broyden between) follows it, every probe
    counted; the same run on the nominal system counts one Jacobian per tick."""
    true = perturbed_arm(panda, 1e-3, np.radians(0.2), seed=3)
    path = T.pose_path(panda, seed=1, speed=0.3, rot_speed=0.6)
    system = methods.make_system(true, "unknown", probe=1e-6)
    res = methods.track(true, path, dt=2e-3, a_max=20.0, method="kernel:gain=0.5", system=system,
                        refresh=100)
    refreshes = -(-res.ticks // 100)
    assert res.total_violations == 0
    late = res.t > 0.2 * res.t[-1]      # after the start's model-error transient
    assert res.error[late].max() < 1e-3 and res.rot_error[late].max() < np.radians(0.1)
    assert res.counts.observations == res.ticks + panda.dof * refreshes
    assert res.counts.jacobian_updates == refreshes
    nominal = methods.make_system(true, "nominal", model=panda)
    res = methods.track(true, path, dt=2e-3, a_max=20.0, method="qp:gain=0.5", system=nominal)
    assert res.counts.jacobian_updates == res.ticks == res.counts.observations
    assert res.error[late].max() < 1e-3


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), v=st.floats(0.01, 5.0), a=st.floats(0.1, 100.0),
       dt=st.sampled_from([1e-4, 1e-3, 1e-2]))
def test_braking_bound_keeps_every_box_non_empty(seed, v, a, dt):
    """Any step taken inside the box leaves the next box non-empty (the module's invariant),
    also near a limit and at full speed toward it."""
    arm = models.load_arm("paper")
    lim = T.Limits.of(arm, dt, v, a)
    rng = np.random.default_rng(seed)
    q = arm.upper - rng.uniform(0, 0.05, arm.dof) * (arm.upper - arm.lower)
    s_prev = np.zeros(arm.dof)
    for _ in range(300):
        lo, hi = T.limits.raw_box(q, s_prev, lim)
        assert np.all(lo <= hi + 1e-15), (lo, hi)
        u = rng.choice([0.0, 1.0, rng.uniform()], size=arm.dof)   # the ends of the box, or inside
        s = lo + u * (hi - lo)
        q, s_prev = q + s, s
        assert np.all(q <= arm.upper + 1e-12) and np.all(q >= arm.lower - 1e-12)


@needs_kernel
def test_compiled_box_equals_python_box():
    from methods.track import _jit

    arm = models.load_arm("panda")
    rng = np.random.default_rng(0)
    for dt, a in ((1e-3, 20.0), (1e-2, np.inf)):
        lim = T.Limits.of(arm, dt, None, a)
        for _ in range(50):
            q = rng.uniform(arm.lower, arm.upper)
            s_prev = rng.uniform(-1, 1, arm.dof) * lim.v_max * dt
            lo, hi = np.empty(arm.dof), np.empty(arm.dof)
            _jit.box(q, s_prev, lim.rows, lo, hi)
            plo, phi = T.step_box(q, s_prev, lim)
            assert np.allclose(lo, plo, rtol=1e-12, atol=1e-15)
            assert np.allclose(hi, phi, rtol=1e-12, atol=1e-15)


@needs_kernel
def test_threads_give_the_serial_result(panda):
    """Each thread has its own scratch: runs on one arm in two threads equal the serial run."""
    import threading

    path = T.figure_eight(panda, seed=3, speed=0.5)
    serial = methods.track(panda, path, dt=2e-3, a_max=20.0)
    results: list = [None, None]

    def run(i: int) -> None:
        results[i] = methods.track(panda, path, dt=2e-3, a_max=20.0)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        assert np.array_equal(r.q, serial.q)


def test_interpolation_between_samples():
    """Linear in position, along the geodesic in rotation: the midpoint of I and exp(w) is
    exp(w / 2) (closed form)."""
    import pinocchio as pin

    w = np.array([0.3, -0.2, 0.5])
    path = T.Path(np.array([0.0, 2.0]), np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]),
                  np.stack([np.eye(3), pin.exp3(w)]))
    x, R = path.sample(np.array([0.0, 0.5, 1.0, 2.0, 5.0]))
    assert np.allclose(x[1], [0.25, 0.5, 0.75]) and np.allclose(x[4], [1.0, 2.0, 3.0])
    assert np.allclose(R[2], pin.exp3(0.5 * w), atol=1e-14)
    assert np.allclose(R[1], pin.exp3(0.25 * w), atol=1e-14)


def test_catalog_names_as_methods_solve_takes_them():
    """``track("panda", circle("panda"))`` is the same run as with the loaded Arm; an unknown
    name is a named error."""
    import methods
    import models

    arm = models.load_arm("panda")
    by_name = methods.track("panda", methods.track.line("panda"), dt=1e-3)
    by_arm = methods.track(arm, methods.track.line(arm), dt=1e-3)
    assert np.array_equal(by_name.q, by_arm.q)
    with pytest.raises(methods.InvalidProblem, match="not a catalog arm"):
        methods.track.circle("nope")
