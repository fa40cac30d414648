"""The compiled kernel against Pinocchio and against the Python methods of the same rule."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

import methods
import models
from methods.kernel import starts

pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)

ARMS = ["paper", "panda", "xarm7", "ur5", "kinova"]


@pytest.fixture(scope="module")
def arms():
    return {name: models.load_arm(name) for name in ARMS}


def kernel(arm):
    return methods.kernel.methods.kernel_for(arm)


@pytest.mark.parametrize("name", ARMS)
def test_fk_and_jacobian_equal_pinocchio(arms, name):
    arm = arms[name]
    k = kernel(arm)
    rng = np.random.default_rng(7)
    for _ in range(1000):
        q = rng.uniform(arm.lower, arm.upper)
        p, R, G = k.fk_and_jacobian(q)
        T = arm.placement(q)
        np.testing.assert_allclose(p, T.translation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(R, T.rotation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(G, arm.frame_jacobian(q), rtol=0, atol=1e-12)


def test_the_paper_arms_mimic_joints_are_read_from_the_model(arms):
    chain = kernel(arms["paper"]).chain
    # az1, el1, unelevate (mimic el1 x -1), az2, reelevate (mimic el1 x +1), el2
    assert chain.mult.tolist() == [1.0, 1.0, -1.0, 1.0, 1.0, 1.0]
    el1 = arms["paper"].joint_names.index("el1")
    assert chain.qidx[1] == chain.qidx[2] == chain.qidx[4] == el1


def test_prismatic_joint_fk_and_jacobian(tmp_path):
    """A revolute-prismatic-revolute chain with an unaligned axis, built by URDF."""
    urdf = tmp_path / "rpr.urdf"
    urdf.write_text("""<robot name="rpr">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="0.1 0.2 0.3"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0 0" rpy="0 0.5 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.5" upper="0.5" effort="1" velocity="1"/></joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.1 0.2" rpy="0.3 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>""")
    arm = models.load_arm(urdf, end_frame="l3")
    assert kernel(arm).chain.jtype.tolist() == [0, 1, 0]
    rng = np.random.default_rng(1)
    for _ in range(200):
        q = rng.uniform(arm.lower, arm.upper)
        p, R, G = kernel(arm).fk_and_jacobian(q)
        np.testing.assert_allclose(p, arm.fk(q), atol=1e-12)
        np.testing.assert_allclose(G, arm.frame_jacobian(q), atol=1e-12)


def test_log3_equals_pinocchio_also_near_0_and_pi():
    from methods.kernel import _jit

    rng = np.random.default_rng(3)
    out = np.empty(3)
    for angle in [0.0, 1e-9, 1e-5, 0.3, 2.0, np.pi - 1e-2, np.pi - 1e-4, np.pi - 1e-7, np.pi]:
        for _ in range(20):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            R = np.ascontiguousarray(pin.exp3(angle * axis))
            _jit.log3(R, out)
            np.testing.assert_allclose(pin.exp3(out), R, atol=1e-12)   # a log of R
            assert np.linalg.norm(out) <= np.pi + 1e-12
            if angle < np.pi - 1e-6:   # at pi, w and -w are both logs
                np.testing.assert_allclose(out, pin.log3(R), atol=1e-9)


RULES = [("lm", {"variant": "sugihara", "w": 0.5, "w_n": 1e-3}, ("kernel-lm", {})),
         ("lm", {"variant": "chan-lawrence", "w": 0.1}, ("kernel-lm", {})),
         ("newton-const", {"h": 1.0}, ("kernel-newton", {}))]


@pytest.mark.parametrize("python_name,params,kern", RULES)
@pytest.mark.parametrize("pose", [False, True])
@pytest.mark.parametrize("name", ["panda", "paper", "kinova"])
def test_same_step_as_the_python_method(arms, python_name, params, kern, pose, name):
    if pose and name == "paper":
        pytest.skip("4 joints: the pose task is over-determined, G G^T singular")
    arm = arms[name]
    py = methods.get(python_name, **params)
    kp = {k: v for k, v in params.items() if k != "h"}
    km = methods.get(kern[0], **(kp if kern[0] == "kernel-lm" else {"h": params["h"]}))
    code, w, w_n, alpha = km.rule()
    system = methods.make_system(arm)
    rng = np.random.default_rng(11)
    tested = 0
    for _ in range(50):
        q, qt = rng.uniform(arm.lower, arm.upper), rng.uniform(arm.lower, arm.upper)
        Tt = arm.placement(qt)
        if pose:
            T = arm.placement(q)
            f = np.concatenate([Tt.translation - T.translation, pin.log3(Tt.rotation @ T.rotation.T)])
            G = arm.frame_jacobian(q)
        else:
            f, G = Tt.translation - arm.fk(q), arm.jacobian(q)
        problem = methods.Problem(q, Tt.translation)
        expected = py.step(None, problem, system, q, G, f)
        dq = kernel(arm).one_step(q, Tt.translation, Tt.rotation if pose else None, code, w, w_n, alpha)
        # 1e-12, or the forward-error bound of the m x m solve where that is larger: a
        # near-singular 6 x 6 Newton system gives steps of tens of rad whose rounding the
        # condition number amplifies
        lam = py.damping(f) if python_name == "lm" else 0.0
        cond = np.linalg.cond(G @ G.T + lam * np.eye(len(f)))
        bound = 10 * cond * np.finfo(float).eps * np.abs(expected).max()
        assert np.abs(dq - expected).max() <= max(1e-12, bound), (cond, bound)
        tested += bound <= 1e-12
    assert tested >= (5 if pose else 40)   # draws held to 1e-12 itself (pose on 6 joints: few)


@pytest.mark.parametrize("python_name,params,kern", RULES)
@pytest.mark.parametrize("norm,stop_test,pose", [("2", "before_step", False), ("inf", "after_step", False),
                                                 ("1", "before_step", False), ("2", "before_step", True)])
def test_same_iterates_as_the_python_method(arms, python_name, params, kern, norm, stop_test, pose):
    """Without restarts and the no-progress test, the whole run is the Python method's."""
    if pose and python_name == "newton-const":
        pytest.skip("undamped near-singular 6 x 6 steps amplify rounding over 30 updates "
                    "(1e-8 apart after 19); the one-step test holds them to the solve's error bound")
    arm = arms["panda"]
    kp = dict(params) if kern[0] == "kernel-lm" else {"h": params["h"]}
    km = methods.get(kern[0], stall_window=0, pose_stall_window=0, **kp)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q0, qt = rng.uniform(arm.lower, arm.upper), rng.uniform(arm.lower, arm.upper)
        T = arm.placement(qt)
        problem = methods.Problem(q0, T.translation, tol=1e-8 if not pose else 1e-6, max_iter=30,
                                  enforce_limits=True, norm=norm, stop_test=stop_test,
                                  target_rotation=T.rotation if pose else None)
        task = "pose" if pose else "position"
        a = methods.get(python_name, **params).solve(problem, methods.make_system(arm), task)
        b = km.solve(problem, methods.make_system(arm), task)
        assert a.status == b.status and a.counts.joint_updates == b.counts.joint_updates
        np.testing.assert_allclose(b.trace_q, a.trace_q, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(b.trace_renewed, a.trace_renewed)
        assert np.isclose(a.error, b.error, rtol=1e-6, atol=1e-12)
        assert b.counts.jacobian_updates == a.counts.jacobian_updates
        # the Python pose loop observes the start twice (position, then pose); the kernel once
        assert b.counts.observations == a.counts.observations - pose == 1 + b.counts.joint_updates


def test_python_and_compiled_starts_are_the_same_numbers():
    from methods.kernel import _jit

    lo, hi = np.array([-1.0, 0.0, -3.0]), np.array([1.0, 2.0, 3.0])
    for seed in (0, 1, 2**40 + 3):
        for k in (0, 1, 7):
            q = np.empty(3)
            _jit.draw_start(seed, k, lo, hi, q)
            np.testing.assert_array_equal(q, starts.start(seed, k, lo, hi))
            assert np.all((q >= lo) & (q <= hi))
    u = [starts.uniform(0, m) for m in range(2000)]
    assert 0.45 < np.mean(u) < 0.55 and min(u) >= 0 and max(u) < 1


def test_restarts_are_reproducible_from_the_seed(arms):
    arm = arms["panda"]
    far = methods.Problem(arm.lower * 0.5 + arm.upper * 0.5, [3.0, 0.0, 0.0], max_iter=30,
                          enforce_limits=True)   # unreachable: every attempt fails
    system = methods.make_system(arm)
    a = methods.get("kernel-lm", restarts=4, seed=9).solve(far, system)
    b = methods.get("kernel-lm", restarts=4, seed=9).solve(far, system)
    c = methods.get("kernel-lm", restarts=4, seed=10).solve(far, system)
    assert a.status is not methods.Status.CONVERGED and a.counts.restarts == 4
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.trace_q, b.trace_q)
    assert a.counts == b.counts
    assert not np.array_equal(a.q, c.q)
    lo, hi = starts.draw_box(arm.lower, arm.upper)
    np.testing.assert_array_equal(a.trace_q[0], starts.start(9, 4, lo, hi))  # the last attempt's start
    assert a.counts.observations == 5 + a.counts.joint_updates


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova", "paper"])
@pytest.mark.parametrize("pose", [False, True])
def test_limits_are_never_left(arms, name, pose):
    arm = arms[name]
    rng = np.random.default_rng(2)
    m = methods.get("kernel-newton", restarts=3)
    for _ in range(40):
        qt = rng.uniform(arm.lower - 0.5, arm.upper + 0.5)   # targets partly outside the limits
        T = arm.placement(qt)
        problem = methods.Problem(rng.uniform(arm.lower, arm.upper), T.translation, max_iter=30,
                                  enforce_limits=True, target_rotation=T.rotation if pose else None)
        res = m.solve(problem, methods.make_system(arm))
        assert np.all(res.trace_q >= arm.lower) and np.all(res.trace_q <= arm.upper)
        if res.converged:
            assert np.linalg.norm(arm.fk(res.q) - T.translation) < problem.tol


def test_counts_equal_the_trace_of_one_attempt(arms):
    arm = arms["xarm7"]
    rng = np.random.default_rng(4)
    problem = methods.Problem(rng.uniform(arm.lower, arm.upper), arm.fk(rng.uniform(arm.lower, arm.upper)),
                              max_iter=50, enforce_limits=True)
    res = methods.get("kernel-lm").solve(problem, methods.make_system(arm))
    assert res.counts.joint_updates == len(res.trace_q) - 1
    assert res.counts.jacobian_updates == int(res.trace_renewed.sum())
    assert res.counts.observations == res.counts.joint_updates + 1 and res.counts.restarts == 0
    assert np.isclose(res.error, np.linalg.norm(problem.target - arm.fk(res.q)), rtol=1e-9, atol=1e-14)


def test_no_progress_ends_an_attempt():
    """On an unreachable target the error stops falling: the attempt ends with no_progress."""
    arm = models.load_arm("paper")
    problem = methods.Problem(np.radians([30, 45, 30, 15]), [20.0, 0.0, 0.0], max_iter=300)
    res = methods.get("kernel-lm").solve(problem, methods.make_system(arm))
    assert res.status is methods.Status.NO_PROGRESS and res.counts.joint_updates < 300
    # window 0: the problem's own (default) no-progress test applies instead, and ends it later
    own = methods.get("kernel-lm", stall_window=0).solve(problem, methods.make_system(arm))
    assert own.status is methods.Status.NO_PROGRESS
    assert res.counts.joint_updates < own.counts.joint_updates < 300
    # both off: the iteration cap
    off = methods.get("kernel-lm", stall_window=0).solve(
        dataclasses.replace(problem, progress_window=None), methods.make_system(arm))
    assert off.status is methods.Status.MAX_ITER and off.counts.joint_updates == 300


def test_kernel_methods_refuse_other_systems_and_bad_parameters(arms):
    problem = methods.Problem(np.zeros(4), [2.0, 2.0, 2.0])
    with pytest.raises(methods.InvalidProblem, match="known system"):
        methods.get("kernel-lm").solve(problem, methods.make_system(arms["paper"], "unknown"))
    with pytest.raises(methods.InvalidParameter, match="restarts"):
        methods.get("kernel-lm", restarts=-1)
    with pytest.raises(methods.InvalidParameter, match="variant"):
        methods.get("kernel-lm", variant="wampler")
    with pytest.raises(methods.InvalidParameter, match="h"):
        methods.get("kernel-newton", h=2.0)


@pytest.mark.parametrize("name", ["panda", "kinova"])
def test_clamping_keeps_the_limits_and_solves_at_least_as_often(arms, name):
    """clamp=true holds joints at a bound the step pushes out of: never outside the limits, and
    on these targets at least as many solved as plain clipping."""
    arm = arms[name]
    rng = np.random.default_rng(17)
    wins = {False: 0, True: 0}
    for i in range(40):
        T = arm.placement(arm.random_configuration(rng))
        problem = methods.Problem(arm.random_configuration(rng), T.translation, tol=1e-6, max_iter=30,
                                  enforce_limits=True, target_rotation=T.rotation)
        for clamp in (False, True):
            res = methods.get("kernel-lm", w=0.1, clamp=clamp, restarts=3, seed=i).solve(
                problem, methods.make_system(arm), "pose")
            assert np.all(res.trace_q >= arm.lower) and np.all(res.trace_q <= arm.upper)
            wins[clamp] += res.converged
    assert wins[True] >= wins[False] and wins[True] >= 30
    with pytest.raises(methods.InvalidParameter, match="clamp"):
        methods.get("kernel-lm", clamp="yes")


@pytest.mark.parametrize("after_step,restarts,pose", [(False, 0, False), (True, 3, False), (False, 2, True)])
def test_a_solve_in_slices_is_the_same_numbers_as_one_call(arms, after_step, restarts, pose):
    """With a time limit the kernel runs in slices of 1, 8, 64, ... joint updates, resuming
    from its buffers; far from the limit the result is bit for bit that of one call."""
    arm = arms["panda"]
    k = kernel(arm)
    q0 = arm.lower * 0.6 + arm.upper * 0.4
    rotation = arm.placement(q0).rotation if pose else None
    for target in ([3.0, 0.0, 0.0], arm.fk(arm.lower * 0.3 + arm.upper * 0.7)):
        common = dict(tol=1e-12, rot_tol=1e-9, max_iter=700, restarts=restarts, seed=3, limits=True,
                      rule=0, w=0.1, w_n=1e-3, alpha=1.0, stall_window=0, after_step=after_step)
        one = k.run(q0, target, rotation, **common)
        sliced = k.run(q0, target, rotation, time_limit=1e3, **common)
        assert one.status == sliced.status and one.attempts == sliced.attempts
        assert (one.joint_updates, one.jacobian_updates, one.observations) == (
            sliced.joint_updates, sliced.jacobian_updates, sliced.observations)
        assert one.joint_updates > 9   # at least three slices (1, 8, 64, ...)
        np.testing.assert_array_equal(sliced.q, one.q)
        np.testing.assert_array_equal(sliced.trace_q, one.trace_q)
        np.testing.assert_array_equal(sliced.trace_jac, one.trace_jac)
        assert sliced.error == one.error


def test_the_trace_is_capped_the_counts_stay_exact(arms):
    """Past _jit.TRACE_ROWS rows the trace keeps iterates 0 .. TRACE_ROWS - 2 and the last one;
    the buffers do not grow with max_iter (max_iter = 10**9 allocates the same)."""
    from methods.kernel import _jit

    arm = arms["paper"]
    system = methods.make_system(arm)
    cap = _jit.TRACE_ROWS
    # steps of alpha = 1e-3 of the LM step: the error falls by ~0.999 per update, no stall, no
    # convergence to 1e-12 within cap + 500 updates
    far = methods.Problem(np.radians([30, 45, 30, 15]), arm.fk(np.radians([-20, 60, 10, 40])),
                          tol=1e-12, max_iter=cap + 500, progress_window=None)
    m = methods.get("kernel-lm", stall_window=0, alpha=1e-3)
    res = m.solve(far, system)
    assert res.status is methods.Status.MAX_ITER and res.counts.joint_updates == cap + 500
    assert res.counts.jacobian_updates == cap + 500 and res.counts.observations == cap + 501
    assert res.trace_q.shape == (cap, arm.dof)
    np.testing.assert_array_equal(res.trace_q[-1], res.q)
    np.testing.assert_allclose(res.trace_r[-1], arm.fk(res.q), atol=1e-12)
    head = m.solve(dataclasses.replace(far, max_iter=cap - 2), system)   # its whole trace: cap - 1 rows
    np.testing.assert_array_equal(res.trace_q[:-1], head.trace_q)
    assert _jit.buffer_size(7, 9, 10**9, 5) == _jit.buffer_size(7, 9, cap, 5)


def test_a_continuous_joint_is_wrapped_not_clipped_at_pi(arms):
    """kinova's first joint is continuous: from -3.0 to a solution at +3.0 the short way
    crosses pi (0.28 rad); clipped at -pi it would have to turn 6 rad the other way."""
    arm = arms["kinova"]
    k = kernel(arm)
    assert k.wrap.tolist() == [1.0, 0.0, 0.0, 1.0, 0.0, 1.0]   # the continuous joints
    assert kernel(arms["panda"]).wrap.sum() == 0   # every range below 2 pi
    assert kernel(arms["ur5"]).wrap.sum() == 6   # [-2 pi, 2 pi], the elbow [-pi, pi]
    q_star = np.array([3.0, 2.5, 4.0, 1.0, 2.0, -0.5])   # away from singular configurations
    q0 = q_star.copy()
    q0[0] = -3.0
    T = arm.placement(q_star)
    res = methods.get("kernel-lm", stall_window=0, pose_stall_window=0).solve(
        methods.Problem(q0, T.translation, target_rotation=T.rotation, max_iter=30, tol=1e-8,
                        rot_tol=1e-8, enforce_limits=True), methods.make_system(arm), "pose")
    assert res.converged and res.counts.joint_updates <= 8
    assert np.all(res.trace_q >= arm.lower) and np.all(res.trace_q <= arm.upper)
    assert np.any(res.trace_q[:, 0] > 3.0) and abs(res.q[0] - 3.0) < 1e-6   # crossed pi
