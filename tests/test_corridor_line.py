"""corridor-line: counting, limits, the step rules, no endless loops; corridor-qp under OSQP's
iteration cap."""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models
from methods.corridor_line import RULES, clamped_step, damped_step
from methods.path import arm_batch_fk, path_deviation, path_metrics

from .conftest import PAPER_TARGET


def test_paper_scenario_straight_and_cheap(paper_arm, paper_problem):
    ref = methods.get("newton-adaptive").solve(paper_problem, methods.make_system(paper_arm))
    res = methods.get("corridor-line").solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged
    c = res.counts
    assert c.joint_updates <= 48 and c.jacobian_updates <= 10
    dev = path_deviation(paper_arm.fk, res.trace_q, res.trace_r[0], PAPER_TARGET, samples=32)[0]
    ref_dev = path_deviation(paper_arm.fk, ref.trace_q, ref.trace_r[0], PAPER_TARGET, samples=4)[0]
    assert dev <= ref_dev
    assert len(res.step_rules) == c.joint_updates and set(res.step_rules) <= set(RULES)
    # secant updates are recorded where the trace says, Jacobian updates likewise
    assert c.secant_updates == int(res.trace_secant.sum()) > 0
    assert c.jacobian_updates == int(res.trace_renewed.sum())


def test_unknown_system_costs(paper_arm, paper_problem):
    res = methods.get("corridor-line").solve(paper_problem, methods.make_system(paper_arm, "unknown"))
    assert res.converged
    c = res.counts
    assert c.observations == 1 + c.joint_updates + 4 * c.jacobian_updates


def test_damped_and_clamped_steps_against_lstsq():
    rng = np.random.default_rng(1)
    G, dr = rng.normal(size=(3, 7)), rng.normal(size=3)
    # lam = 0: the minimum-norm solution (numpy's lstsq, independently)
    assert np.allclose(damped_step(G, dr, 0.0), np.linalg.lstsq(G, dr, rcond=None)[0])
    lo, hi = np.full(7, -0.1), np.full(7, 0.1)
    dq, clamped = clamped_step(G, dr, 0.0, lo, hi)
    assert np.all(dq >= lo) and np.all(dq <= hi)
    free = (np.abs(dq) < 0.1 - 1e-12)
    if clamped and free.sum() >= 3:  # the free joints solve what the clamped ones leave
        assert np.allclose(G @ dq, dr, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_limits_honoured_on_panda(seed):
    from study.scenario import arm_named

    panda = arm_named("panda")
    rng = np.random.default_rng(seed)
    q0, q1 = panda.random_configuration(rng), panda.random_configuration(rng)
    p = methods.Problem(q0=q0, target=panda.fk(q1), tol=1e-3, enforce_limits=True)
    res = methods.get("corridor-line").solve(p, methods.make_system(panda))
    assert np.all(res.trace_q >= panda.lower - 1e-12) and np.all(res.trace_q <= panda.upper + 1e-12)
    assert res.status in (methods.Status.CONVERGED, methods.Status.NO_PROGRESS,
                          methods.Status.STALLED)


def test_no_endless_loop_on_an_unreachable_target(paper_arm):
    p = methods.Problem(q0=np.radians([30, 45, 30, 15]), target=np.array([9.0, 0.0, 0.0]),
                        tol=1e-3, max_iter=5000)
    res = methods.get("corridor-line").solve(p, methods.make_system(paper_arm))
    assert res.status in (methods.Status.NO_PROGRESS, methods.Status.STALLED)
    assert res.counts.joint_updates < 1000


def test_corridor_qp_under_the_iteration_cap_still_steps(paper_arm, paper_problem):
    res = methods.get("corridor-qp", solver_max_iter=1).solve(paper_problem,
                                                              methods.make_system(paper_arm))
    assert res.status is not methods.Status.SOLVER_FAILED
    assert res.counts.joint_updates > 0 and res.converged
    assert len(res.step_rules) == res.counts.joint_updates
    assert "fallback" in res.step_rules or "qp-reset" in res.step_rules


def test_corridor_qp_limits_honoured_under_the_cap():
    from study.scenario import arm_named

    panda = arm_named("panda")
    rng = np.random.default_rng(5)
    q0, q1 = panda.random_configuration(rng), panda.random_configuration(rng)
    p = methods.Problem(q0=q0, target=panda.fk(q1), tol=1e-3, enforce_limits=True, max_iter=300)
    res = methods.get("corridor-qp", solver_max_iter=1).solve(p, methods.make_system(panda))
    assert res.status is not methods.Status.SOLVER_FAILED
    assert np.all(res.trace_q >= panda.lower - 1e-12) and np.all(res.trace_q <= panda.upper + 1e-12)


#: two scenarios on which the line step, uncapped, carried the end point metres past the target
OVERSHOOT_CASES = {
    "paper": ([0.03500727924, -2.184641248816, 2.480391684214, 0.149635695911],
              [-0.100283413248, 1.23414727124, 0.255758965095], 1e-3, False, "after_step"),
    "kinova": ([-2.324293333855, 1.077445647856, 4.14758538172, -1.483546697107, 2.349820667415,
                1.059733411243], [-0.163708179695, -0.14475507824, -0.262098222541], 1e-4, True,
               "before_step"),
}


@pytest.mark.parametrize("arm_name", sorted(OVERSHOOT_CASES))
def test_never_passes_the_target(arm_name):
    from study.scenario import arm_named

    arm = arm_named(arm_name)
    q0, target, tol, limits, stop = OVERSHOOT_CASES[arm_name]
    p = methods.Problem(q0=np.array(q0), target=np.array(target), tol=tol, stop_test=stop,
                        max_iter=5000, enforce_limits=limits)
    res = methods.get("corridor-line").solve(p, methods.make_system(arm))
    assert res.converged
    m = path_metrics(arm_batch_fk(arm), res.trace_q, res.trace_r[0], p.target, samples=32)
    assert m.overshoot <= tol
    # and it went the straight way: path length within 5 % of the line's
    assert m.length_ratio <= 1.05
    assert m.segment_deviation == pytest.approx(m.line_deviation, abs=tol)


def test_broyden_renewal_is_a_fresh_estimate(paper_arm):
    """Every Jacobian update corridor-line makes on the Broyden system is a finite-difference
    estimate (n probe observations each), and what it renews to is the Jacobian at q."""
    q0, target, tol, _, stop = OVERSHOOT_CASES["paper"]
    p = methods.Problem(q0=np.array(q0), target=np.array(target), tol=tol, stop_test=stop)
    sys_b = methods.make_system(paper_arm, "broyden")
    res = methods.get("corridor-line").solve(p, sys_b)
    assert res.converged
    c = res.counts
    assert c.jacobian_updates >= 2     # the start and at least one renewal
    assert c.observations == 1 + c.joint_updates + 4 * c.jacobian_updates
    assert c.jacobian_updates == int(res.trace_renewed.sum())
    q = res.trace_q[len(res.trace_q) // 2]
    sys_b.jacobian(q)                   # a held estimate exists; then corrected by a secant step
    sys_b.jacobian(q + 0.3)
    before = sys_b.counts.jacobian_updates
    G = sys_b.renew_jacobian(q + 0.3)
    assert sys_b.counts.jacobian_updates == before + 1 and sys_b.last_jacobian == "jacobian"
    assert np.allclose(G, paper_arm.jacobian(q + 0.3), atol=1e-4)


def test_cut_short_of_the_target_against_closed_form():
    """With a miss linear in the step, p(l) = c l, the cut t is the largest power of 1/2 with
    along + t (u.G dq + 2 c ||G dq||) <= L + tol / 4, found here in closed form."""
    from methods.corridor_line import CorridorLine

    rng = np.random.default_rng(3)
    u = np.array([1.0, 0.0, 0.0])
    for _ in range(20):
        G, dq = rng.normal(size=(3, 7)), rng.normal(size=7) * 0.1
        move = G @ dq
        if move @ u <= 0:
            dq, move = -dq, -move
        c, L, tol = 0.05, 1.0, 1e-3
        along = L - 0.5 * (move @ u) * rng.uniform(0.1, 1.0)     # the step would pass the target
        t = CorridorLine._short_of_target(G, dq, u, along, L, tol, lambda length: c * length)
        t_star = (L + tol / 4 - along) / (move @ u + 2 * c * np.linalg.norm(move))
        assert t <= t_star < 2 * t or (t == 1.0 and t_star >= 1.0)
    # past the bound already: no cut (the step cannot undo it)
    assert CorridorLine._short_of_target(G, dq, u, L + tol, L, tol, lambda length: 0.0) == 1.0


#: real-arm starts (the tuning split's shifted generator, tol 1e-4) where the line stops at the
#: joint limits: panda needs the rescue with the pull to mid-range, xarm7 the one toward a
#: solution at the target
RESCUE_CASES = {
    "panda": ([1.799435834744, -0.122643451765, 0.568164562486, -0.303054111099, -0.4286805775,
               2.997178365885, -0.013439099273], [0.290601243537, -0.111764080213, 0.841530632826]),
    "xarm7": ([3.565200175629, -1.432989541695, 0.404564184719, 3.547095925018, 3.875854723132,
               -0.77361390684, -1.775011624935], [0.300797438996, 0.037507902963, 0.139419971813]),
}


def _rescue_problem(arm_name):
    from study.scenario import arm_named

    arm = arm_named(arm_name)
    q0, target = RESCUE_CASES[arm_name]
    return arm, methods.Problem(q0=np.array(q0), target=np.array(target), tol=1e-4,
                                stop_test="before_step", max_iter=5000, enforce_limits=True)


@pytest.mark.parametrize("arm_name", sorted(RESCUE_CASES))
def test_rescue_goes_back_along_its_path_and_converges(arm_name):
    arm, p = _rescue_problem(arm_name)
    plain = methods.get("corridor-line", rescue=0).solve(p, methods.make_system(arm))
    assert plain.status is methods.Status.NO_PROGRESS     # the line alone stops at the limits
    res = methods.get("corridor-line").solve(p, methods.make_system(arm))
    assert res.converged and "retrace" in res.step_rules
    assert len(res.step_rules) == res.counts.joint_updates
    assert np.all(res.trace_q >= arm.lower - 1e-12) and np.all(res.trace_q <= arm.upper + 1e-12)
    # the first way back is the first attempt's path reversed, joint for joint, to q0
    n = res.step_rules.index("retrace")
    assert np.array_equal(res.trace_q[n:2 * n + 1], res.trace_q[n::-1])
    m = path_metrics(arm_batch_fk(arm), res.trace_q, res.trace_r[0], p.target, samples=16)
    assert m.overshoot <= p.tol
    # a straight path still: within a few corridors of the segment (newton-adaptive's
    # median on these arms is about 12 mm)
    assert m.segment_deviation <= 0.03
    if arm_name == "xarm7":    # the second rescue: its model search counted as solver calls
        assert res.counts.solver_calls > 0 and res.counts.solver_iterations > 0
        back = np.array([r == "retrace" for r in res.step_rules], int)
        assert (np.diff(back) == 1).sum() == 2     # two ways back
    else:
        assert res.counts.solver_calls == 0


def test_no_model_search_without_a_model():
    """On the unknown system there is no model to find a solution on: the mid-range rescue
    only, no solver calls."""
    arm, p = _rescue_problem("xarm7")
    res = methods.get("corridor-line").solve(p, methods.make_system(arm, "unknown"))
    assert res.counts.solver_calls == 0 and "retrace" in res.step_rules


#: converged real-arm runs that once passed the target by more than tol (kinova 0.3 mm and ur5
#: 0.11 mm at tol 0.1 mm, after the line was given up: the rescue keeps to the line now; ur5
#: 5.4 mm at tol 1 mm on the final approach: the cut short of the target, without which it
#: still passes it by 5.4 mm)
APPROACH_CASES = [
    ("kinova", [1.26202123144, 2.130428720638, 5.558611827643, -2.303623803953, 4.718477711515,
                -0.890173458543], [-0.017243746964, 0.105332207999, 0.96987644616], 1e-4),
    ("ur5", [-1.556630829024, 4.499892308147, 3.105904575107, -4.51630372721, -5.711267429332,
             0.269262652794], [-0.045719377573, -0.022220683028, 0.280919012741], 1e-4),
    ("ur5", [2.190225741554, -1.612224215333, 2.266354026743, 0.889748813686, -0.078838925451,
             -1.520914237259], [-0.017845049973, -0.217414031315, 0.002248914694], 1e-3),
    # the second rescue's pull toward a solution near the target (3.5 mm past it without the
    # pull's second-order term in the cut)
    ("ur5", [1.6489032429175285, 3.802178458351994, -2.1097796577168175, 4.575198843167268,
             -6.04172085401323, -5.6940856942342934],
     [0.019738237876449037, 0.07657189682255336, -0.3062092879189399], 1e-3),
]


@pytest.mark.parametrize("arm_name,q0,target,tol", APPROACH_CASES)
def test_final_approach_stays_short_of_the_target(arm_name, q0, target, tol):
    from study.scenario import arm_named

    arm = arm_named(arm_name)
    p = methods.Problem(q0=np.array(q0), target=np.array(target), tol=tol, stop_test="before_step",
                        max_iter=5000, enforce_limits=True)
    res = methods.get("corridor-line").solve(p, methods.make_system(arm))
    assert res.converged
    m = path_metrics(arm_batch_fk(arm), res.trace_q, res.trace_r[0], p.target, samples=32,
                     continuous=arm.continuous)
    assert m.overshoot <= tol


def test_the_rescue_is_for_joints_stopped_at_a_limit():
    """The rescue's trigger: a bounded joint at its limit somewhere on the path; a path with
    every joint inside its range (a plant's noise floor, a singularity) takes none, and a
    continuous joint has no limit to stop at."""
    from methods.corridor_line import LIMIT_HIT, CorridorLine

    system = methods.make_system(models.load_arm("panda"), "known")
    lo, hi = np.asarray(system.lower), np.asarray(system.upper)
    mid = (lo + hi) / 2
    assert not CorridorLine._hit_limit(system, [mid, mid + 0.1 * (hi - mid)])
    at = mid.copy()
    at[3] = hi[3]
    assert CorridorLine._hit_limit(system, [mid, at])
    near = mid.copy()
    near[5] = lo[5] + 10 * LIMIT_HIT
    assert not CorridorLine._hit_limit(system, [near])


def test_no_cut_short_of_the_target_on_a_noisy_plant(paper_arm, monkeypatch):
    """On a noisy plant the predicted miss is the readings' noise (about 2.5 sigma), so the
    cut short of the target would shrink every step near it and stop on a lucky reading: it
    is left out there, and kept on an exact system."""
    from methods.corridor_line import CorridorLine

    calls = []
    real = CorridorLine._short_of_target

    def spy(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(CorridorLine, "_short_of_target", staticmethod(spy))
    problem = methods.Problem((paper_arm.lower + paper_arm.upper) / 2, PAPER_TARGET, tol=6.5e-3)
    noisy = methods.make_system(paper_arm, "unknown", noise=5e-4, seed=1)
    res = methods.get("corridor-line").solve(problem, noisy)
    assert res.counts.joint_updates > 0 and not calls
    methods.get("corridor-line").solve(problem, methods.make_system(paper_arm, "unknown"))
    assert calls
