"""The external peers (pink, rtb-lm): registered as external, known system only, joint order
mapped by name, honest counts, the same success on a few panda targets as the study's check."""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models
from methods.peers import UnsupportedArm


def _targets(arm: models.Arm, n: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        T = arm.placement(arm.random_configuration(rng))
        yield arm.random_configuration(rng), T


@pytest.fixture(scope="module")
def panda():
    return models.load_arm("panda")


@pytest.mark.parametrize("name", ["pink", "rtb-lm"])
def test_registered_as_external_known_only(name):
    e = methods.entry(name) if name in methods.available() else None
    if e is None:
        pytest.skip(f"{name} unavailable: {methods.unavailable().get(name)}")
    assert e.external and e.systems == ("known",)
    assert set(e.tasks) == {"position", "pose"}
    assert name not in methods.available(include_external=False)


def test_pink_position_reaches_targets_within_limits(panda):
    pytest.importorskip("pink")
    pytest.importorskip("daqp")
    system = methods.make_system(panda)
    solver = methods.get("pink")
    for q0, T in _targets(panda, 5):
        res = solver.solve(methods.Problem(q0, T.translation, max_iter=200, enforce_limits=True),
                           system)
        assert res.converged, res.message
        assert np.linalg.norm(models.load_arm("panda").fk(res.q) - T.translation) < 1e-4
        assert panda.within_limits(res.q)
        # every count is measured from pink's loop
        c = res.counts
        assert c.joint_updates == len(res.trace_q) - 1 == c.jacobian_updates == c.solver_calls
        assert c.observations == c.joint_updates + 1
        assert res.counts == system.counts


def test_pink_pose(panda):
    pytest.importorskip("pink")
    system = methods.make_system(panda)
    q0, T = next(_targets(panda, 1, seed=11))
    problem = methods.Problem(q0, T.translation, max_iter=300, enforce_limits=True,
                              target_rotation=T.rotation)
    res = methods.get("pink").solve(problem, system, "pose")
    P = panda.placement(res.q)
    assert res.converged, res.message
    assert np.linalg.norm(P.translation - T.translation) < 1e-4
    assert np.linalg.norm(methods.peers.pin.log3(T.rotation @ P.rotation.T)) < 1e-3


def test_pink_on_paper_arm_with_mimic_joints():
    pytest.importorskip("pink")
    arm = models.load_arm("paper")
    q0 = np.radians([30.0, 45.0, 30.0, 15.0])
    target = np.array([0.0, 4.0, 2.0])
    res = methods.get("pink").solve(methods.Problem(q0, target, max_iter=200), methods.make_system(arm))
    assert res.converged
    assert np.linalg.norm(models.paper_closed_form(res.q) - target) < 1e-4


def test_rtb_lm_position_and_joint_order(panda):
    pytest.importorskip("roboticstoolbox")
    system = methods.make_system(panda)
    solver = methods.get("rtb-lm", slimit=5)
    solved = 0
    for q0, T in _targets(panda, 5):
        res = solver.solve(methods.Problem(q0, T.translation, max_iter=100, enforce_limits=True),
                           system)
        err = np.linalg.norm(models.load_arm("panda").fk(res.q) - T.translation)
        if res.converged:
            solved += 1
            assert err < 1e-4 and panda.within_limits(res.q)
        assert res.counts.joint_updates == res.counts.jacobian_updates >= 1
        assert len(res.trace_q) == 2  # the toolbox returns only the final q
    assert solved >= 3


def test_rtb_lm_kinova_continuous_joints_are_wrapped():
    pytest.importorskip("roboticstoolbox")
    arm = models.load_arm("kinova")
    system = methods.make_system(arm)
    for q0, T in _targets(arm, 4, seed=2):
        res = methods.get("rtb-lm", slimit=3).solve(
            methods.Problem(q0, T.translation, max_iter=100, enforce_limits=True), system)
        assert np.all(np.abs(res.q[[0, 3, 5]]) <= np.pi)
        if res.converged:
            assert np.linalg.norm(arm.fk(res.q) - T.translation) < 1e-4


def test_rtb_lm_refuses_mimic_joints_clearly():
    pytest.importorskip("roboticstoolbox")
    arm = models.load_arm("paper")
    problem = methods.Problem(np.radians([30.0, 45.0, 30.0, 15.0]), [0.0, 4.0, 2.0])
    with pytest.raises(UnsupportedArm, match="mimic"):
        methods.get("rtb-lm").solve(problem, methods.make_system(arm))


@pytest.mark.parametrize("name", ["pink", "rtb-lm"])
def test_peers_need_the_known_system(panda, name):
    if name not in methods.available():
        pytest.skip(f"{name} unavailable")
    q0 = np.zeros(7) + 0.1 * np.arange(7) - 0.3
    q0[3] = -1.0
    problem = methods.Problem(q0, [0.3, 0.2, 0.5])
    with pytest.raises(methods.InvalidProblem, match="known system"):
        methods.get(name).solve(problem, methods.make_system(panda, "unknown"))


def test_pose_needs_a_target_rotation(panda):
    if "pink" not in methods.available():
        pytest.skip("pink unavailable")
    q0 = 0.5 * (panda.lower + panda.upper)
    with pytest.raises(methods.InvalidProblem, match="target_rotation"):
        methods.get("pink").solve(methods.Problem(q0, [0.3, 0.2, 0.5]), methods.make_system(panda),
                                  "pose")


@pytest.mark.parametrize("name", ["pink", "rtb-lm"])
def test_peers_are_validated_by_method_solve(panda, name, monkeypatch):
    # one validation path for every method: the peers run under methods.base.Method.solve
    if name not in methods.available():
        pytest.skip(f"{name} unavailable")
    calls = []
    real = methods.Method.solve

    def spy(self, problem, system, task="position"):
        calls.append(self.name)
        return real(self, problem, system, task)

    monkeypatch.setattr(methods.Method, "solve", spy)
    system = methods.make_system(panda)
    q0, T = next(_targets(panda, 1, seed=3))
    res = methods.get(name).solve(methods.Problem(q0, T.translation, max_iter=100), system)
    assert calls == [name]
    assert res.counts == system.counts and len(res.trace_renewed) == len(res.trace_q)
    with pytest.raises(methods.InvalidProblem, match="outside|limit"):
        methods.get(name).solve(
            methods.Problem(panda.upper + 0.5, T.translation, enforce_limits=True), system)
    assert calls == [name, name]


def test_pink_trace_marks_every_jacobian(panda):
    pytest.importorskip("pink")
    q0, T = next(_targets(panda, 1, seed=7))
    res = methods.get("pink").solve(methods.Problem(q0, T.translation, max_iter=200),
                                    methods.make_system(panda))
    assert res.converged, res.message
    c = res.counts
    assert c.jacobian_updates == res.trace_renewed.sum() == c.joint_updates >= 1
    assert not res.trace_renewed[-1]  # converged there: no QP, no Jacobian
    np.testing.assert_allclose(res.trace_r, [panda.fk(q) for q in res.trace_q], atol=1e-12)


def _replay_chan(ets, Tep, q0, ilimit, tol_E, mask):
    """ik_LM's rule step by step in numpy (Chan: lambda = E, k = 1): the number of steps it
    takes before E < tol_E (or ilimit), an independent count."""
    W = np.diag(mask)
    q = np.array(q0, float)
    for k in range(ilimit):
        T = ets.eval(q)
        e = np.zeros(6)
        e[:3] = Tep[:3, 3] - T[:3, 3]
        E = 0.5 * e @ W @ e
        if E < tol_E:
            return k
        J = ets.jacob0(q)
        q = q + np.linalg.solve(J.T @ W @ J + E * np.eye(len(q)), J.T @ W @ e)
    return ilimit


def test_rtb_lm_counts_its_steps_within_max_iter(panda):
    """One search of max_iter 10: the joint updates equal a replay of its rule and never
    exceed 10 (the toolbox's own counter ends one higher); with 3 searches, at most 30."""
    pytest.importorskip("roboticstoolbox")
    from methods.peers import _rtb_chain

    ets, perm, _ = _rtb_chain(panda, "rtb-lm")
    system = methods.make_system(panda)
    mask = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    tops = 0
    for q0, T in _targets(panda, 25, seed=11):
        problem = methods.Problem(q0, T.translation, max_iter=10, enforce_limits=True)
        res = methods.get("rtb-lm").solve(problem, system)
        Tep = np.eye(4)
        Tep[:3, 3] = T.translation
        steps = _replay_chan(ets, Tep, q0[perm], 10, 0.5 * problem.tol ** 2, mask)
        assert res.counts.joint_updates == res.counts.jacobian_updates == steps <= 10
        assert res.counts.observations == steps + (steps < 10)
        tops += steps == 10
    assert tops >= 1   # some runs use the whole budget: the cap itself is exercised
    far = methods.Problem(q0, [0.95, 0.0, 0.333], max_iter=10, enforce_limits=True)   # unreachable
    res = methods.get("rtb-lm", slimit=3).solve(far, system)
    assert not res.converged and 1 <= res.counts.joint_updates <= 30
