"""``kernel-nullspace``: the compiled kernel with a null-space term (methods.kernel_nullspace).

Checked against things computed independently of the kernel: first-order optimality at its
answer by central differences of phi (Pinocchio's Jacobian), the paper arm's scanned self-motion
curve, the task motion of a step with and without the term, the best of several branches
against one, and named errors."""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models
from methods.secondary import Secondary, posture_distance

from .test_redundancy import _central, _self_motion

pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason="numba unavailable")
NAME = "kernel-nullspace"


@pytest.fixture(scope="module")
def panda() -> models.Arm:
    return models.load_arm("panda")


def _secondary(kind: str, q_ref: np.ndarray) -> Secondary:
    return Secondary(kind, q_ref=q_ref) if kind == "posture" else Secondary(kind)


@pytest.mark.parametrize("kind", ["posture", "limits", "manipulability"])
def test_the_answer_is_stationary_by_finite_differences(panda, kind):
    """At the secondary phase's last iterate the gradient of phi (central differences of phi
    itself, Pinocchio's Jacobian for manipulability) has no component in the null space of the
    task and of the joints held at a limit: (I - J_F^+ J_F) grad_F phi = 0 over the free joints F,
    to the stop rule's accuracy.  A wrong gradient in the kernel would stop where the true
    projected gradient is not 0."""
    rng = np.random.default_rng(21)
    checked = 0
    span = panda.upper - panda.lower
    for _ in range(12):
        q0, q1, q_ref = (panda.random_configuration(rng) for _ in range(3))
        sec = _secondary(kind, q_ref)
        problem = methods.Problem(q0, panda.fk(q1), tol=1e-3, enforce_limits=True, max_iter=2000,
                                  secondary=sec)
        res = methods.get(NAME, restarts=10, secondary_iter=1500, step_tol=1e-9).solve(
            problem, methods.KnownSystem(panda))
        if not res.converged or res.counts.joint_updates >= 1500:
            continue   # (the secondary phase cut by its cap, not ended by the stop rule: a slow
            # descent along a bound, stationary only in the limit)
        # the answer is the best iterate within tol (with a step back to it as the trace's last
        # row, trace_h nan there, it may sit inside the tol ball, off the exact solution set)
        last = res.trace_q[-2] if len(res.trace_q) > 1 and np.isnan(res.trace_h[-1]) else res.q
        value = lambda x: sec.value(x, panda.lower, panda.upper, panda.jacobian)  # noqa: E731
        assert value(res.q) <= value(last) + 1e-12
        free = np.minimum(last - panda.lower, panda.upper - last) / span > 1e-6
        if free.sum() <= 3:
            continue
        g = _central(value, last)[free]
        J = panda.jacobian(last)[:, free]
        null = g - np.linalg.pinv(J) @ (J @ g)
        assert np.abs(null).max() <= 1e-4 * max(1.0, np.abs(g).max()), (kind, null)
        checked += 1
    assert checked >= 3


def test_finds_the_scanned_optimum_on_the_paper_arm(paper_arm):
    """The paper arm's one redundant DoF scanned (as tests.test_redundancy does for the Python
    formulations): started on the self-motion curve 0.3 rad before the posture minimum, one
    attempt ends at the scanned minimum, the task kept to tol."""
    target = np.array([2.0, 2.0, 2.0])
    q_sol = methods.get("lm").solve(methods.Problem(np.radians([30.0, 45.0, 30.0, 15.0]), target,
                                                    tol=1e-12), methods.KnownSystem(paper_arm)).q
    curve = _self_motion(paper_arm, q_sol, target, 200, 0.01)
    row = paper_arm.jacobian(curve[100])[0]
    q_ref = curve[100] + 0.2 * row / np.linalg.norm(row)
    phi = np.linalg.norm(curve - q_ref, axis=1)
    i = int(np.argmin(phi))
    assert 40 < i < len(curve) - 40
    problem = methods.Problem(curve[i - 30], target, tol=1e-6, max_iter=2000,
                              secondary=Secondary("posture", q_ref=q_ref))
    res = methods.get(NAME, step_tol=1e-9, secondary_iter=1500).solve(problem, methods.KnownSystem(paper_arm))
    assert res.converged, res.message
    assert res.error < 1e-6
    assert posture_distance(res.q, q_ref) == pytest.approx(phi[i], abs=2e-4)
    assert posture_distance(res.q, q_ref) >= phi[i] - 1e-4


@pytest.mark.parametrize("kind", ["posture", "limits", "manipulability"])
def test_the_null_space_term_leaves_the_task_motion_unchanged(panda, kind):
    """One step from the same q with and without the objective: G dq agrees to the first order
    (the term is projected on the null space of G, no step bound or limit active), and the
    term did move q."""
    rng = np.random.default_rng(22)
    for _ in range(4):
        q0, q1, q_ref = (panda.random_configuration(rng) for _ in range(3))
        kw = dict(q0=q0, target=panda.fk(q1), tol=1e-6, max_iter=1, enforce_limits=False)
        m = methods.get(NAME, dq_max=100.0)
        plain = m.solve(methods.Problem(**kw), methods.KnownSystem(panda))
        res = m.solve(methods.Problem(**kw, secondary=_secondary(kind, q_ref)), methods.KnownSystem(panda))
        G = panda.jacobian(q0)
        a, b = res.trace_q[1] - q0, plain.trace_q[1] - q0
        assert np.abs(G @ (a - b)).max() < 1e-9 * max(1.0, np.abs(G @ b).max())
        assert np.abs(a - b).max() > 1e-6


def test_priority_on_random_cases(panda):
    """Random targets: no success lost against the same method (same restarts) without the term,
    every converged answer within tol and the limits along its whole trace, and the posture
    distance no worse than without the term."""
    rng = np.random.default_rng(23)
    m = methods.get(NAME, restarts=10, branches=4)
    for _ in range(6):
        q0, q1, q_ref = (panda.random_configuration(rng) for _ in range(3))
        kw = dict(q0=q0, target=panda.fk(q1), tol=1e-3, enforce_limits=True, max_iter=400)
        plain = m.solve(methods.Problem(**kw), methods.KnownSystem(panda))
        res = m.solve(methods.Problem(**kw, secondary=Secondary("posture", q_ref=q_ref)),
                      methods.KnownSystem(panda))
        assert res.converged or not plain.converged
        if res.converged:
            assert np.linalg.norm(panda.fk(res.q) - kw["target"]) < 1e-3
            assert all(panda.within_limits(x, 1e-9) for x in res.trace_q)
            assert np.array_equal(res.trace_q[-1], res.q)
        if res.converged and plain.converged:
            assert posture_distance(res.q, q_ref) <= posture_distance(plain.q, q_ref) + 1e-9


def test_more_branches_never_do_worse(panda):
    """The attempts are seeded: the run with 8 branches contains the run with 1, so its phi is
    at most the single attempt's, and over a few cases strictly better somewhere (a global
    choice among IK branches)."""
    ur5 = models.load_arm("ur5")
    rng = np.random.default_rng(24)
    better = 0
    for _ in range(5):
        q0, q1, q_ref = (ur5.random_configuration(rng) for _ in range(3))
        q_ref = np.clip(q_ref, -np.pi, np.pi)
        problem = methods.Problem(q0, ur5.fk(q1), tol=1e-3, enforce_limits=True, max_iter=400,
                                  secondary=Secondary("posture", q_ref=q_ref))
        one = methods.get(NAME, restarts=20, branches=1, own_start=False).solve(
            problem, methods.KnownSystem(ur5))
        many = methods.get(NAME, restarts=20, branches=8, own_start=False).solve(
            problem, methods.KnownSystem(ur5))
        assert one.converged and many.converged
        a, b = posture_distance(one.q, q_ref), posture_distance(many.q, q_ref)
        assert b <= a + 1e-12
        better += b < a - 1e-3
        assert many.counts.restarts >= 7
    assert better >= 1


def test_without_an_objective_it_is_the_kernels_lm_step(panda):
    """No objective: the first iterate within tol ends the run, the steps those of kernel-lm
    (the same rule) from the same start."""
    rng = np.random.default_rng(25)
    q0, q1 = panda.random_configuration(rng), panda.random_configuration(rng)
    problem = methods.Problem(q0, panda.fk(q1), tol=1e-4, max_iter=100)
    a = methods.get(NAME, w=1.0, dq_max=1e9, stall_window=0).solve(problem, methods.KnownSystem(panda))
    b = methods.get("kernel-lm", w=1.0, stall_window=0).solve(problem, methods.KnownSystem(panda))
    assert a.counts.joint_updates == b.counts.joint_updates
    assert np.allclose(a.trace_q, b.trace_q, atol=1e-12)


def test_methods_solve_routes_a_kernel_method_with_an_objective(panda):
    rng = np.random.default_rng(26)
    q_ref = panda.random_configuration(rng)
    target = panda.fk(panda.random_configuration(rng))
    res = methods.solve(panda, target, method="kernel-lm", posture=q_ref, max_iter=400, tol=1e-4)
    plain = methods.solve(panda, target, method="kernel-lm", max_iter=400, tol=1e-4)
    assert res.method == NAME and res.converged
    assert np.linalg.norm(panda.fk(res.q) - target) < 1e-4
    assert posture_distance(res.q, q_ref) < posture_distance(plain.q, q_ref)
    assert res.counts.restarts >= 1   # branches compared inside the one call


def test_bad_inputs_are_named_errors(panda):
    for kw, what in ((dict(gain=-1.0), "gain"), (dict(gain=1.5), "gain"), (dict(branches=0), "branches"),
                     (dict(restarts=-1), "restarts"), (dict(restarts=10_001), "restarts"),
                     (dict(secondary_iter=2.5), "secondary_iter"),
                     (dict(own_start=1), "own_start"), (dict(fd_step=0.0), "fd_step"),
                     (dict(w=-0.1), "w")):
        with pytest.raises(methods.InvalidParameter, match=what):
            methods.get(NAME, **kw)
    q0 = (panda.lower + panda.upper) / 2
    short = methods.Problem(q0, panda.fk(q0) + 0.1, secondary=Secondary("posture", q_ref=np.zeros(3)))
    with pytest.raises(methods.InvalidProblem, match="q_ref has 3 entries, the arm has 7"):
        methods.get(NAME).solve(short, methods.KnownSystem(panda))
    far = methods.Problem(q0, panda.fk(q0) + 0.1, secondary=Secondary("posture", q_ref=panda.upper + 0.5))
    with pytest.raises(methods.InvalidProblem, match="outside the joint limits"):
        methods.get(NAME).solve(far, methods.KnownSystem(panda))
    with pytest.raises(methods.InvalidProblem, match="known system only"):
        methods.get(NAME).solve(methods.Problem(q0, panda.fk(q0) + 0.1),
                                methods.make_system(panda, "unknown"))


def test_a_changed_kernel_source_drops_the_cached_machine_code(tmp_path):
    """The cache of the null-space module is keyed by the SHA-1 of methods/kernel/_jit.py (the
    functions it inlines): a stale stamp deletes its cache files, the right one keeps them."""
    from methods.kernel import _jit_nullspace as jn

    cached = tmp_path / f"{jn.SOURCE.stem}.solve-1.py311.nbi"
    other = tmp_path / "_jit.run-1.py311.nbi"
    for f in (cached, other):
        f.write_text("x")
    (tmp_path / jn.STAMP).write_text("stale\n")
    jn._refresh(tmp_path)
    assert not cached.exists() and other.exists()
    cached.write_text("x")
    jn._refresh(tmp_path)   # the stamp now matches
    assert cached.exists()
