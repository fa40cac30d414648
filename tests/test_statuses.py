"""Honest statuses and bounded runs (issue items 1-5).

A result is ``converged`` only when the q it returns meets tol; a start within tol is
converged with 0 joint updates; every loop ends on an unreachable target whatever max_iter
is (the no-progress test, :class:`methods.base.Progress`) or when the time limit is reached;
an exception of an external solver becomes a status.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import methods
import models

from .conftest import PAPER_Q0, small_stages

OWN_METHODS = [m for m in methods.available() if not methods.entry(m).external]
PEERS = [m for m in methods.available() if methods.entry(m).external]
JUDGE = {name: models.load_arm(name) for name in ("paper", "panda")}  # independent FK


def fk_error(arm_name: str, q: np.ndarray, target: np.ndarray, norm: str = "2") -> float:
    return float(np.linalg.norm(target - JUDGE[arm_name].fk(q), {"2": 2, "1": 1, "inf": np.inf}[norm]))


# ------------------------------------------------------------------ item 1: converged = meets tol
# found on the code before this change under "after_step" (it tested the error before the last
# step and returned the point after it): corridor-qp "converged" at 0.0049 (1-norm, tol 1e-4),
# nlp-casadi at 0.0010048 (1-norm, tol 1e-3)
CASES = {
    "corridor": (np.array([0.8605556614246863, -1.4464727375963786, -2.8841484100105235,
                           -3.03774645687452]),
                 np.array([2.6376436407111408, 1.4431961305339565, 4.212863322536576]), 1e-4),
    "nlp": (np.array([-2.5337603971424527, 1.5420495476953402, 1.347196479010516,
                      1.6158312839405546]),
            np.array([0.03844349959562412, -0.23744588874140982, -5.994925532475099]), 1e-3),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("norm", ["1", "2"])
@pytest.mark.parametrize("name", OWN_METHODS)
def test_converged_means_the_returned_q_meets_tol(paper_arm, name, norm, case):
    q0, target, tol = CASES[case]
    problem = methods.Problem(q0, target, tol=tol, norm=norm, stop_test="after_step",
                              max_iter=300)
    res = methods.get(name).solve(problem, methods.make_system(paper_arm))
    if res.converged:
        assert fk_error("paper", res.q, target, norm) < problem.tol, res.message


def test_after_step_keeps_iterating_while_the_step_lands_above_tol(paper_arm):
    """The "after_step" rule (Problem.met): the step from a point within tol is counted, and
    the run goes on until that step lands within tol too."""
    p = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=0.04, stop_test="after_step")
    assert p.met(0.01, None)             # the start within tol: no step
    assert not p.met(0.01, 0.05)         # first point within tol: one more step
    assert p.met(0.01, 0.02)             # the step from within tol landed within tol
    assert not p.met(0.05, 0.01)         # ... and landed outside: not converged
    b = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=0.04, stop_test="before_step")
    assert b.met(0.01, 0.05) and not b.met(0.05, 0.01)


# ------------------------------------------------------------------ item 2: start within tol
@pytest.mark.parametrize("stop_test", ["before_step", "after_step"])
@pytest.mark.parametrize("name", OWN_METHODS + [p for p in PEERS if p != "rtb-lm"])
def test_a_start_within_tol_is_converged_with_no_update(paper_arm, name, stop_test):
    target = paper_arm.fk(PAPER_Q0)
    problem = methods.Problem(PAPER_Q0, target, tol=1e-6, stop_test=stop_test)
    res = methods.get(name).solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.CONVERGED, res.message
    assert res.counts.joint_updates == 0 and len(res.trace_q) == 1
    assert res.counts.jacobian_updates == 0 and res.counts.solver_calls == 0


def test_full_newton_aimed_at_the_folded_arm_is_converged_not_singular(paper_arm):
    q0 = np.array([0.0, 0.0, np.pi, 0.0])   # L1 = L2: the folded arm's tip is at the origin,
    assert np.linalg.norm(paper_arm.fk(q0)) < 1e-12  # a singular configuration
    problem = methods.Problem(q0, [0.0, 0.0, 0.0], tol=1e-4, stop_test="after_step")
    res = methods.get("newton-const", h=1.0).solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.CONVERGED and res.counts.joint_updates == 0


# ------------------------------------------------------------------ item 3: bounded runs
def _unreachable_cases():
    for name in OWN_METHODS + PEERS:
        yield name, "panda" if name == "rtb-lm" else "paper"


@pytest.mark.parametrize("name,arm_name", list(_unreachable_cases()))
def test_an_unreachable_target_ends_whatever_max_iter(name, arm_name):
    arm = JUDGE[arm_name]
    q0 = PAPER_Q0 if arm_name == "paper" else np.zeros(arm.dof) + 0.3
    problem = methods.Problem(q0, [100.0, 100.0, 100.0], tol=1e-4, max_iter=10**9)
    res = methods.get(name).solve(problem, methods.make_system(arm))
    assert res.status is not methods.Status.CONVERGED
    assert np.all(np.isfinite(res.q)) and res.error > 100
    # ik_LM: capped at RTB_MAX_ILIMIT per search (it reports one iteration more than its limit)
    bound = 100_001 if name == "rtb-lm" else 5 * problem.progress_window
    assert res.counts.joint_updates <= bound
    assert res.wall_time_s < 10.0   # a termination check, generous on a loaded machine


@pytest.mark.parametrize("name", [m for m in OWN_METHODS if m not in ("nlp-casadi", "nlp-secondary")])
def test_a_tolerance_below_rounding_ends_with_a_status(paper_arm, name):
    problem = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=1e-300, max_iter=10**9)
    res = methods.get(name).solve(problem, methods.make_system(paper_arm))
    # kernel-lm lands on the target exactly (error 0.0 by Pinocchio too): only that is converged
    exact = res.status is methods.Status.CONVERGED and fk_error("paper", res.q, problem.target) == 0.0
    assert exact or res.status in (methods.Status.NO_PROGRESS, methods.Status.STALLED), res.message
    assert res.counts.joint_updates < 20_000


@pytest.mark.parametrize("name", OWN_METHODS + [p for p in PEERS if p != "rtb-lm"])
def test_the_time_limit_ends_every_loop(paper_arm, name):
    problem = methods.Problem(PAPER_Q0, [100.0, 100.0, 100.0], tol=1e-4, max_iter=10**9,
                              time_limit=1e-9, progress_window=None)
    res = methods.get(name).solve(problem, methods.make_system(paper_arm))
    if name == "nlp-casadi" and res.status is methods.Status.INFEASIBLE:
        pytest.skip("IPOPT found its local minimum before its first accepted iterate")
    assert res.status is methods.Status.TIME_LIMIT, res.message
    assert res.counts.joint_updates == 1 and "time limit" in res.message


def _brute_force_stop(errors: list[float], K: int, rho: float) -> int | None:
    """The first update k >= K with min(e_(k-K+1..k)) >= rho min(e_0..e_(k-K)), by definition."""
    for k in range(K, len(errors)):
        if min(errors[k - K + 1:k + 1]) >= rho * min(errors[:k - K + 1]):
            return k
    return None


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.0, 10.0), min_size=1, max_size=40), st.integers(1, 8),
       st.floats(0.01, 1.0))
def test_no_progress_rule_matches_its_definition(errors, K, rho):
    from methods.base import Progress

    problem = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], progress_window=K, progress_ratio=rho)
    watch = Progress(problem, errors[0])
    stopped = None
    for k, e in enumerate(errors[1:], start=1):
        end = watch.update(e)
        if end is not None:
            assert end[0] is methods.Status.NO_PROGRESS
            stopped = k
            break
    assert stopped == _brute_force_stop(errors, K, rho)


def test_stall_restart_rule_of_the_kernel(paper_arm):
    """K = 5, rho = 10^-0.5: ||f|| must fall by sqrt(10) (||f||^2 by 10) every 5 updates."""
    from methods.base import Progress

    problem = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], progress_window=5,
                              progress_ratio=10 ** -0.5)
    fast = Progress(problem, 1.0)
    assert all(fast.update(0.5 ** k) is None for k in range(1, 60))   # 2^5 = 32 > sqrt(10)
    slow = Progress(problem, 1.0)
    ends = [slow.update(0.9 ** k) for k in range(1, 7)]                # 0.9^5 = 0.59 > 0.316
    assert ends[:4] == [None] * 4 and ends[4][0] is methods.Status.NO_PROGRESS


def test_paper_runs_do_not_trigger_the_progress_test(paper_arm, paper_problem):
    for name, kinds in (("newton-const", ("known", "unknown")), ("newton-adaptive", ("known", "unknown"))):
        for kind in kinds:
            res = methods.get(name).solve(paper_problem, methods.make_system(paper_arm, kind))
            assert res.converged, res.message


# ------------------------------------------------------------------ item 4: solver exceptions
class _NanAt(models.Plant):
    """A plant whose ``at``-th observation is NaN (a sensor fault)."""

    def __init__(self, arm: models.Arm, at: int):
        super().__init__(arm)
        self.at, self.n = at, 0

    def observe(self, q):
        self.n += 1
        return np.full(3, np.nan) if self.n == self.at else super().observe(q)


@pytest.mark.parametrize("at", [2, 3, 5])
@pytest.mark.parametrize("name", [m for m in OWN_METHODS if "unknown" in methods.entry(m).systems])
def test_a_nan_observation_becomes_a_status(paper_arm, name, at):
    problem = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=1e-3, max_iter=100)
    res = methods.get(name).solve(problem, methods.UnknownSystem(_NanAt(paper_arm, at)))
    assert res.status in (methods.Status.DIVERGED, methods.Status.SINGULAR,
                          methods.Status.SOLVER_FAILED), res.message
    assert res.message


def test_an_osqp_exception_becomes_solver_failed(paper_arm, monkeypatch):
    import osqp

    def boom(self, *a, **kw):
        raise osqp.OSQPException(4)

    monkeypatch.setattr(osqp.OSQP, "solve", boom)
    problem = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=1e-3)
    res = methods.get("qp-osqp").solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.SOLVER_FAILED and "OSQP raised" in res.message
    # corridor-qp never ends on a solver failure: a cold restart, then its closed-form step
    res = methods.get("corridor-qp").solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.CONVERGED, res.message
    assert res.step_rules and set(res.step_rules) == {"fallback"}


def test_a_casadi_exception_becomes_solver_failed(paper_arm, monkeypatch):
    from methods import qp_casadi

    real = qp_casadi.CasadiBoxQP.solve

    def wrapped(self, P, c, l, u):
        self.solver = lambda **kw: (_ for _ in ()).throw(RuntimeError("conic plugin exploded"))
        return real(self, P, c, l, u)

    monkeypatch.setattr(qp_casadi.CasadiBoxQP, "solve", wrapped)
    res = methods.get("qp-casadi").solve(methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0]),
                                         methods.make_system(paper_arm))
    assert res.status is methods.Status.SOLVER_FAILED and "exploded" in res.message


def test_an_ipopt_exception_becomes_solver_failed(paper_arm, monkeypatch):
    from methods import nlp_casadi

    real = nlp_casadi.cached_solver

    class Raising:
        def __call__(self, **kw):
            raise RuntimeError("IPOPT exploded")

    def patched(*a, **kw):
        built = real(*a, **kw)
        return nlp_casadi._Built(built.model, built.fk, built.callback, Raising())

    monkeypatch.setattr(nlp_casadi, "cached_solver", patched)
    res = methods.get("nlp-casadi").solve(methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0]),
                                          methods.make_system(paper_arm))
    assert res.status is methods.Status.SOLVER_FAILED and "exploded" in res.message


@pytest.mark.skipif("pink" not in methods.available(), reason="pink not installed")
def test_a_pink_exception_becomes_solver_failed(paper_arm, monkeypatch):
    import pink

    def boom(*a, **kw):
        raise ValueError("daqp exploded")

    monkeypatch.setattr(pink, "solve_ik", boom)
    res = methods.get("pink").solve(methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0]),
                                    methods.make_system(paper_arm))
    assert res.status is methods.Status.SOLVER_FAILED and "daqp exploded" in res.message


def test_osqp_polish_must_be_a_bool():
    from methods.qp_osqp import OsqpQP

    with pytest.raises(methods.InvalidParameter, match="polish"):
        methods.get("qp-osqp", polish="yes")
    with pytest.raises(methods.InvalidParameter, match="polish"):
        OsqpQP(2, np.eye(2, dtype=bool), methods.Counts(), polish="yes")


# ------------------------------------------------------------------ item 5: a bad run in the study
def test_the_study_survives_a_singular_start(tmp_path: Path):
    from study.config import load_config
    from study.run import run_study

    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text("[scenario]\nq0_deg = [0.0, 0.0, 0.0, 0.0]\n")
    cfg = load_config(cfg_file)
    cfg["comparison"]["methods"] = ["newton-const", "dls"]
    cfg["comparison"]["sweeps"] = {}
    small_stages(cfg)
    tables = run_study(cfg, tmp_path / "out", log=lambda *a: None, stages=["comparison"])
    assert (tmp_path / "out" / "convergence.png").is_file()
    assert (tmp_path / "out" / "index.md").is_file()
    assert len(tables["table1"])


def test_a_method_that_claims_convergence_falsely_is_reported(paper_arm):
    """Method.solve checks the claim at the q returned (a method registered by a user too)."""
    from dataclasses import dataclass

    @dataclass
    class Liar(methods.Method):
        name = "liar"

        def _solve(self, problem, system, rec):
            return methods.Status.CONVERGED, ""

    res = Liar().solve(methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0]), methods.make_system(paper_arm))
    assert res.status is methods.Status.SOLVER_FAILED and "reported convergence" in res.message


def test_full_newton_from_the_paper_start_to_the_origin_is_converged_not_singular(paper_arm):
    """The reported case: the last step lands at 1e-9 m on the folded (singular) arm; under
    "after_step" the step from there cannot be taken, and the q returned meets tol."""
    problem = methods.Problem(PAPER_Q0, [0.0, 0.0, 0.0], tol=1e-4, stop_test="after_step")
    res = methods.get("newton-const", h=1.0).solve(problem, methods.make_system(paper_arm))
    assert res.status is methods.Status.CONVERGED, res.message
    assert fk_error("paper", res.q, np.zeros(3)) < 1e-4
