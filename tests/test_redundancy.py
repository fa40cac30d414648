"""Secondary objectives and the redundancy formulations: gradients, a known optimum, priority,
named errors."""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models
from methods.redundant import direction, null_project
from methods.secondary import Secondary, limit_margin, manipulability, posture_distance

HIERARCHICAL = ["nullspace", "task-priority", "hqp", "sns"]
FORMULATIONS = HIERARCHICAL + ["qp-posture"]


@pytest.fixture(scope="module")
def panda() -> models.Arm:
    return models.load_arm("panda")


def _central(fun, q, d=1e-6):
    g = np.zeros(q.size)
    for k in range(q.size):
        e = np.zeros(q.size)
        e[k] = d
        g[k] = (fun(q + e) - fun(q - e)) / (2 * d)
    return g


# ---------------------------------------------------------------------------- gradients
@pytest.mark.parametrize("kind", ["posture", "limits", "manipulability"])
@pytest.mark.parametrize("pose", [False, True])
def test_gradient_matches_finite_differences_of_the_value(panda, kind, pose):
    """grad phi (analytic; manipulability: m tr(J^+ dJ) with dJ from the analytic Jacobian)
    against central differences of phi itself."""
    rng = np.random.default_rng(3)
    q_ref = panda.random_configuration(rng)
    sec = Secondary(kind, q_ref=q_ref) if kind == "posture" else Secondary(kind)
    jac = panda.frame_jacobian if pose else panda.jacobian
    for _ in range(3):
        q = panda.random_configuration(rng)
        g = sec.gradient(q, panda.lower, panda.upper, jac)
        fd = _central(lambda x: sec.value(x, panda.lower, panda.upper, jac), q)
        assert np.allclose(g, fd, rtol=1e-5, atol=1e-8 * max(1.0, np.abs(fd).max()))


def test_manipulability_gradient_on_the_unknown_system_is_counted(panda):
    """On the unknown system the gradient comes from finite-difference Jacobians, every one of
    its observations counted, and it agrees with the known arm's gradient."""
    rng = np.random.default_rng(4)
    q = panda.random_configuration(rng)
    sec = Secondary("manipulability")
    unknown = methods.make_system(panda, "unknown", probe=1e-7, scheme="central")
    before = unknown.counts.observations
    g_u = sec.gradient(q, panda.lower, panda.upper, lambda x: unknown.jacobian(x), step=1e-3)
    spent = unknown.counts.observations - before
    n = panda.dof
    assert spent == (2 * n + 1) * 2 * n     # J(q) and J(q +- d e_k), 2n central probes each
    g_k = sec.gradient(q, panda.lower, panda.upper, panda.jacobian)
    assert np.allclose(g_u, g_k, rtol=1e-3, atol=1e-4 * np.abs(g_k).max())


def test_manipulability_is_yoshikawas_measure(panda):
    rng = np.random.default_rng(5)
    J = panda.jacobian(panda.random_configuration(rng))
    assert manipulability(J) == pytest.approx(np.prod(np.linalg.svd(J, compute_uv=False)), rel=1e-10)


def test_limit_margin_and_posture_distance():
    lo, hi = np.array([-1.0, 0.0]), np.array([1.0, 4.0])
    assert limit_margin(np.array([0.0, 1.0]), lo, hi) == pytest.approx(0.25)
    assert posture_distance(np.array([3.0, 4.0]), np.zeros(2)) == pytest.approx(5.0)


# ---------------------------------------------------------------------------- a known optimum
def _self_motion(arm, q, target, steps, ds):
    """The self-motion curve of the paper arm (1 redundant DoF) through q: steps of ds along the
    null vector of J, each corrected back onto the target by Newton; the points."""
    pts, v_prev = [q.copy()], None
    for _ in range(steps):
        J = arm.jacobian(q)
        v = np.linalg.svd(J)[2][-1]
        if v_prev is not None and v @ v_prev < 0:
            v = -v
        q = q + ds * v
        for _ in range(20):
            f = target - arm.fk(q)
            if np.linalg.norm(f) < 1e-13:
                break
            q = q + np.linalg.pinv(arm.jacobian(q)) @ f
        pts.append(q.copy())
        v_prev = v
    return np.array(pts)


@pytest.mark.parametrize("name", HIERARCHICAL + ["nlp-secondary"])
def test_hierarchical_formulations_find_the_scanned_optimum(paper_arm, name):
    """The paper arm's one redundant DoF scanned: along the self-motion curve through a
    solution, the posture distance to q_ref has its minimum at a point the scan finds; every
    hierarchical formulation started on the curve, 0.3 rad of curve before the minimum, ends
    there (the task kept to tol)."""
    target = np.array([2.0, 2.0, 2.0])
    q_sol = methods.get("lm").solve(methods.Problem(np.radians([30.0, 45.0, 30.0, 15.0]), target,
                                                    tol=1e-12), methods.KnownSystem(paper_arm)).q
    curve = _self_motion(paper_arm, q_sol, target, 200, 0.01)
    k = 100   # q_ref: 0.2 rad off the curve at point k, orthogonal to it (along a row of J)
    row = paper_arm.jacobian(curve[k])[0]
    q_ref = curve[k] + 0.2 * row / np.linalg.norm(row)
    phi = np.linalg.norm(curve - q_ref, axis=1)
    i = int(np.argmin(phi))
    assert 40 < i < len(curve) - 40, "the scan must bracket the minimum"
    q0 = curve[i - 30]
    assert np.all(np.diff(phi[i - 30:i + 1]) < 0)   # one basin from the start to the minimum
    problem = methods.Problem(q0, target, tol=1e-6, max_iter=2000,
                              secondary=Secondary("posture", q_ref=q_ref))
    params = {} if name == "nlp-secondary" else {"step_tol": 1e-9, "secondary_iter": 1500}
    res = methods.get(name, **params).solve(problem, methods.KnownSystem(paper_arm))
    assert res.converged, res.message
    assert res.error < 1e-6
    assert posture_distance(res.q, q_ref) == pytest.approx(phi[i], abs=2e-4)
    assert posture_distance(res.q, q_ref) >= phi[i] - 1e-4   # nothing below the scanned minimum


# ---------------------------------------------------------------------------- priority
def test_null_space_term_leaves_the_task_motion_unchanged(panda):
    """Priority at the step: G (dq with the secondary) = G (dq without), to the projector's
    accuracy: exact for the pseudo-inverse projector, within the damping's mu / sigma^2 for
    task-priority and sns, within level 2's slack for hqp (no bounds active)."""
    rng = np.random.default_rng(6)
    problem = methods.Problem(np.zeros(7), np.array([0.4, 0.1, 0.5]), tol=1e-3)
    system = methods.KnownSystem(panda)
    sec = Secondary("posture", q_ref=panda.random_configuration(rng))
    for _ in range(5):
        q = panda.random_configuration(rng)
        G = panda.jacobian(q)
        f = 0.01 * rng.standard_normal(3)
        d = direction(sec, q, system, False)
        assert np.abs(G @ null_project(G, d)).max() < 1e-12
        for name, tol in (("nullspace", 1e-12), ("task-priority", 1e-3), ("sns", 1e-3), ("hqp", None)):
            m = methods.get(name, dq_max=10.0)
            state = m.prepare(problem, system)
            with_d = m.step(state, problem, system, q, G, f, d)
            without = m.step(m.prepare(problem, system), problem, system, q, G, f, None)
            scale = max(np.abs(G @ without).max(), 1e-3)
            bound = (min(1e-5, 0.01 * scale) + 1e-8 if tol is None   # hqp: level 2's slack
                     else tol * scale * 10 + 1e-9)
            assert np.abs(G @ with_d - G @ without).max() <= bound, name
            assert np.abs(with_d - without).max() > 1e-4   # the secondary term did move q


@pytest.mark.parametrize("name", HIERARCHICAL)
def test_priority_on_random_cases(panda, name):
    """Random reachable targets: a converged run with the secondary term meets tol within the
    limits, and its secondary measure is no worse than the same method's without it."""
    rng = np.random.default_rng(8)
    better = 0
    for _ in range(4):
        q0, q1 = panda.random_configuration(rng), panda.random_configuration(rng)
        q_ref = panda.random_configuration(rng)
        kw = dict(q0=q0, target=panda.fk(q1), tol=1e-3, enforce_limits=True, max_iter=400)
        plain = methods.get(name).solve(methods.Problem(**kw), methods.KnownSystem(panda))
        res = methods.get(name).solve(methods.Problem(**kw, secondary=Secondary("posture", q_ref=q_ref)),
                                      methods.KnownSystem(panda))
        if res.converged:
            assert np.linalg.norm(panda.fk(res.q) - kw["target"]) < 1e-3
            assert panda.within_limits(res.q)
            assert np.all([panda.within_limits(x, 1e-9) for x in res.trace_q])
        if res.converged and plain.converged:
            better += posture_distance(res.q, q_ref) < posture_distance(plain.q, q_ref)
    assert better >= 2


def test_pink_posture_and_qp_posture_agree_at_matched_weight(panda):
    """Two implementations of the same weighted problem (pink's QP with daqp; OSQP) end at the
    same posture distance."""
    pytest.importorskip("pink")
    rng = np.random.default_rng(9)
    q0, q1, q_ref = (panda.random_configuration(rng) for _ in range(3))
    problem = methods.Problem(q0, panda.fk(q1), tol=1e-3, enforce_limits=True, max_iter=400,
                              secondary=Secondary("posture", q_ref=q_ref))
    a = methods.get("pink-posture").solve(problem, methods.KnownSystem(panda))
    b = methods.get("qp-posture").solve(problem, methods.KnownSystem(panda))
    assert a.converged and b.converged
    assert posture_distance(a.q, q_ref) == pytest.approx(posture_distance(b.q, q_ref), abs=0.05)


def test_without_secondary_task_priority_is_lm(panda):
    rng = np.random.default_rng(10)
    problem = methods.Problem(panda.random_configuration(rng), panda.fk(panda.random_configuration(rng)),
                              tol=1e-4)
    a = methods.get("task-priority", dq_max=100.0).solve(problem, methods.KnownSystem(panda))
    b = methods.get("lm").solve(problem, methods.KnownSystem(panda))
    assert a.counts.joint_updates == b.counts.joint_updates
    assert np.allclose(a.q, b.q, atol=1e-12)


# ---------------------------------------------------------------------------- named errors
def test_bad_secondary_inputs_are_named_errors(panda):
    with pytest.raises(methods.InvalidProblem, match="not one of"):
        Secondary("comfort")
    with pytest.raises(methods.InvalidProblem, match="needs q_ref"):
        Secondary("posture")
    with pytest.raises(methods.InvalidProblem, match="weights must be >= 0"):
        Secondary("posture", q_ref=np.zeros(7), weights=-np.ones(7))
    with pytest.raises(methods.InvalidProblem, match="not all zero"):
        Secondary("posture", q_ref=np.zeros(7), weights=np.zeros(7))
    with pytest.raises(methods.InvalidProblem, match="non-finite"):
        Secondary("posture", q_ref=[0.0, np.nan])
    with pytest.raises(methods.InvalidProblem, match="weights have 3 entries"):
        Secondary("posture", q_ref=np.zeros(7), weights=np.ones(3))
    with pytest.raises(methods.InvalidProblem, match="must be a methods.secondary.Secondary"):
        methods.Problem(np.zeros(7), np.zeros(3), secondary="posture")
    q0 = (panda.lower + panda.upper) / 2
    system = methods.KnownSystem(panda)
    short = methods.Problem(q0, panda.fk(q0) + 0.1, secondary=Secondary("posture", q_ref=np.zeros(3)))
    with pytest.raises(methods.InvalidProblem, match="q_ref has 3 entries, the arm has 7"):
        methods.get("nullspace").solve(short, system)
    outside = panda.upper + 0.5
    far = methods.Problem(q0, panda.fk(q0) + 0.1, secondary=Secondary("posture", q_ref=outside))
    with pytest.raises(methods.InvalidProblem, match="outside the joint limits"):
        methods.get("hqp").solve(far, system)
    for name in FORMULATIONS:
        with pytest.raises(methods.InvalidParameter, match="gain"):
            methods.get(name, gain=-1.0)
        with pytest.raises(methods.InvalidParameter, match="secondary_iter"):
            methods.get(name, secondary_iter=2.5)


@pytest.mark.parametrize("kind", ["posture", "limits", "manipulability"])
def test_nlp_secondary_improves_on_lm_and_keeps_the_task(panda, kind):
    """The NLP's objective at its answer is no worse than at lm's (both meet the task)."""
    rng = np.random.default_rng(12)
    for _ in range(10):   # a case lm solves
        q0, q1, q_ref = (panda.random_configuration(rng) for _ in range(3))
        kw = dict(q0=q0, target=panda.fk(q1), tol=1e-4, enforce_limits=True, max_iter=300)
        base = methods.get("lm").solve(methods.Problem(**kw), methods.KnownSystem(panda))
        if base.converged:
            break
    sec = Secondary(kind, q_ref=q_ref) if kind == "posture" else Secondary(kind)
    res = methods.get("nlp-secondary").solve(methods.Problem(**kw, secondary=sec), methods.KnownSystem(panda))
    assert base.converged and res.converged, res.message
    assert panda.within_limits(res.q) and np.linalg.norm(panda.fk(res.q) - kw["target"]) < 1e-4
    value = lambda q: sec.value(q, panda.lower, panda.upper, panda.jacobian)  # noqa: E731
    assert value(res.q) <= value(base.q) + 1e-9


def test_pink_posture_refuses_other_objectives(panda):
    pytest.importorskip("pink")
    q0 = (panda.lower + panda.upper) / 2
    problem = methods.Problem(q0, panda.fk(q0) + 0.05, secondary=Secondary("limits"))
    with pytest.raises(methods.UnsupportedTask, match="posture task only"):
        methods.get("pink-posture").solve(problem, methods.KnownSystem(panda))


def test_a_start_within_tol_still_runs_the_secondary_phase(panda):
    rng = np.random.default_rng(11)
    q0, q_ref = panda.random_configuration(rng), panda.random_configuration(rng)
    problem = methods.Problem(q0, panda.fk(q0), tol=1e-3, enforce_limits=True,
                              secondary=Secondary("posture", q_ref=q_ref))
    res = methods.get("hqp").solve(problem, methods.KnownSystem(panda))
    assert res.converged and res.counts.joint_updates > 0
    assert posture_distance(res.q, q_ref) < posture_distance(q0, q_ref)
    plain = methods.get("hqp").solve(methods.Problem(q0, panda.fk(q0), tol=1e-3), methods.KnownSystem(panda))
    assert plain.counts.joint_updates == 0


@pytest.mark.parametrize("kind", ["posture", "manipulability"])
def test_formulations_run_on_the_unknown_system_and_count_there(paper_arm, kind):
    """On the unknown system the Jacobians (and manipulability's gradient) are finite
    differences of observations, all counted: more observations than on the known system for
    the same run, and the secondary measure still improves on the plain run."""
    q0 = np.radians([30.0, 45.0, 30.0, 15.0])
    q_ref = np.array([0.3, 0.2, 0.1, 0.0])
    sec = Secondary(kind, q_ref=q_ref) if kind == "posture" else Secondary(kind)
    kw = dict(q0=q0, target=np.array([2.0, 2.0, 2.0]), tol=1e-3, max_iter=300)
    unknown = methods.make_system(paper_arm, "unknown")
    res = methods.get("task-priority").solve(methods.Problem(**kw, secondary=sec), unknown)
    plain = methods.get("task-priority").solve(methods.Problem(**kw),
                                               methods.make_system(paper_arm, "unknown"))
    assert res.converged and plain.converged
    n = paper_arm.dof
    # every update renews the task Jacobian by n + 1 observations; manipulability's gradient
    # asks 2n + 1 more Jacobians per secondary-phase update
    assert res.counts.observations >= res.counts.joint_updates * (n + 1)
    if kind == "manipulability":
        assert res.counts.observations > 2 * n * res.counts.joint_updates * (n + 1) * 0.5
    jac = paper_arm.jacobian
    value = lambda q: sec.value(q, paper_arm.lower, paper_arm.upper, jac)  # noqa: E731
    assert value(res.q) < value(plain.q)
