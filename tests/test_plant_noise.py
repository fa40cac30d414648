"""The noisy plant: seeded, reproducible noise; sigma = 0 is the exact plant bit for bit; the
noise floor of the stop rule; averaged readings; observations checked; pose on the unknown
and Broyden systems."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import methods
import models
from methods.system import NOISE_FLOOR_K

from .conftest import PAPER_Q0


@pytest.fixture(scope="module")
def panda():
    return models.load_arm("panda")


def test_noise_is_seeded_and_reproducible(paper_arm):
    a = methods.make_system(paper_arm, "unknown", noise=1e-3, seed=7)
    b = methods.make_system(paper_arm, "unknown", noise=1e-3, seed=7)
    c = methods.make_system(paper_arm, "unknown", noise=1e-3, seed=8)
    ra = [a.observe(PAPER_Q0) for _ in range(3)]
    rb = [b.observe(PAPER_Q0) for _ in range(3)]
    rc = [c.observe(PAPER_Q0) for _ in range(3)]
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(ra, rc)
    assert not np.array_equal(ra[0], ra[1])       # a fresh draw per observation


def test_noise_has_the_stated_distribution(paper_arm):
    sigma = 2e-3
    plant = models.Plant(paper_arm, noise=sigma, seed=3)
    e = np.array([plant.observe(PAPER_Q0) for _ in range(4000)]) - paper_arm.fk(PAPER_Q0)
    np.testing.assert_allclose(e.mean(0), 0, atol=4 * sigma / np.sqrt(4000))
    np.testing.assert_allclose(e.std(0), sigma, rtol=0.05)
    assert plant.observations == 4000
    # orientation: R_obs = exp(w) R with w ~ N(0, sigma^2 I) [rad per axis]
    R = paper_arm.placement(PAPER_Q0).rotation
    w = np.array([pin.log3(plant.observe_pose(PAPER_Q0)[1] @ R.T) for _ in range(4000)])
    np.testing.assert_allclose(w.std(0), sigma, rtol=0.05)


# Counts and end errors the code produced before noise existed (commit 83ac96a).  The counts
# are exact; the error is compared within a relative 1e-6: the BLAS kernel of another CPU moves
# its last bits (up to 3e-9 relative on the finite-difference runs), never this far.
BEFORE = {
    ("unknown", "newton-const"): ((823, 823, 4116, 0), 0.039604918814207184),
    ("broyden", "newton-const"): ((822, 1, 827, 821), 0.039718677065610115),
    ("unknown", "corridor-qp"): ((45, 5, 66, 0), 0.0045853484870477515),
}
RTOL_BEFORE = 1e-6


def _run_digest(res):
    """Everything a run produced, as bytes: equal digests are equal runs bit for bit."""
    c = res.counts
    return (res.status, (c.joint_updates, c.jacobian_updates, c.observations, c.secant_updates),
            res.q.tobytes(), res.trace_q.tobytes(), res.trace_r.tobytes(), res.error)


@pytest.mark.parametrize("kind,name", sorted(BEFORE))
def test_zero_noise_reproduces_the_exact_plant(paper_arm, paper_problem, kind, name):
    params = {"h": 0.005} if name == "newton-const" else {}
    runs = {}
    for noise in (None, 0.0):
        sys_kw = {} if noise is None else {"noise": noise, "seed": 5}
        runs[noise] = methods.get(name, **params).solve(
            paper_problem, methods.make_system(paper_arm, kind, **sys_kw))
    # sigma = 0 is the exact plant bit for bit (two runs on this machine)
    assert _run_digest(runs[0.0]) == _run_digest(runs[None])
    res = runs[None]
    c = res.counts
    counts, err = BEFORE[kind, name]
    assert (c.joint_updates, c.jacobian_updates, c.observations, c.secant_updates) == counts
    assert res.error == pytest.approx(err, rel=RTOL_BEFORE)


def test_zero_noise_panda_dls_unchanged(panda):
    rng = np.random.default_rng(5)
    q0, qt = panda.random_configuration(rng), panda.random_configuration(rng)
    p = methods.Problem(q0, panda.fk(qt), tol=1e-4, max_iter=200, enforce_limits=True)
    runs = [methods.get("dls", damping=0.05).solve(
        p, methods.make_system(panda, "unknown", probe=1e-4, **kw)) for kw in ({"noise": 0.0}, {})]
    assert _run_digest(runs[0]) == _run_digest(runs[1])
    res = runs[0]
    assert (res.counts.joint_updates, res.counts.observations) == (6, 49)
    assert res.error == pytest.approx(9.091851452962038e-05, rel=RTOL_BEFORE)


@pytest.mark.parametrize("bad", [-1e-3, float("nan"), float("inf"), "0.1", True])
@pytest.mark.parametrize("kind", ["unknown", "broyden"])
def test_bad_noise_is_refused(paper_arm, kind, bad):
    with pytest.raises(methods.InvalidParameter, match="noise"):
        methods.make_system(paper_arm, kind, noise=bad)
    with pytest.raises(models.PlantError, match="noise"):
        models.Plant(paper_arm, noise=bad)


def test_known_system_takes_no_noise(paper_arm):
    with pytest.raises(methods.InvalidParameter, match="known-system parameter"):
        methods.make_system(paper_arm, "known", noise=1e-3)


def test_tolerance_below_the_noise_floor_is_refused(paper_arm):
    sigma = 5e-4
    system = methods.make_system(paper_arm, "unknown", noise=sigma, probe=0.02)
    floor = NOISE_FLOOR_K * sigma
    problem = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=0.5 * floor, max_iter=5)
    with pytest.raises(methods.ToleranceBelowNoise, match=r"noise floor.*repeats >= 4"):
        methods.get("newton-const", h=1.0).solve(problem, system)
    # the same tolerance with 4 averaged readings is allowed (floor / 2)
    system4 = methods.make_system(paper_arm, "unknown", noise=sigma, probe=0.02, repeats=4)
    methods.get("newton-const", h=1.0).solve(problem, system4)
    # 1-norm: the floor is sqrt(3) larger
    p1 = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=1.2 * floor, norm="1", max_iter=5)
    with pytest.raises(methods.ToleranceBelowNoise):
        methods.get("newton-const", h=1.0).solve(p1, system)
    # the exact plant has no floor
    p0 = methods.Problem(PAPER_Q0, [2.0, 2.0, 2.0], tol=1e-12, max_iter=5)
    methods.get("newton-const", h=1.0).solve(p0, methods.make_system(paper_arm, "unknown"))


def test_bad_repeats(paper_arm):
    for bad in (0, 1.5, -2, True):
        with pytest.raises(methods.InvalidParameter, match="repeats"):
            methods.make_system(paper_arm, "unknown", repeats=bad)


def test_repeats_average_and_count(paper_arm):
    sigma, k = 1e-3, 9
    system = methods.make_system(paper_arm, "unknown", noise=sigma, seed=1, repeats=k)
    e = np.array([system.observe(PAPER_Q0) for _ in range(600)]) - paper_arm.fk(PAPER_Q0)
    assert system.counts.observations == 600 * k       # outside a solve: every observation
    np.testing.assert_allclose(e.std(0), sigma / np.sqrt(k), rtol=0.12)


def test_averaging_only_near_the_target(paper_arm):
    sigma, k = 1e-3, 4
    target = paper_arm.fk(PAPER_Q0)
    problem = methods.Problem(PAPER_Q0 + 0.3, target, tol=3e-3)
    system = methods.make_system(paper_arm, "unknown", noise=sigma, repeats=k)
    system.check_problem(problem)
    system.observe(PAPER_Q0 + 0.3)                 # far: one reading
    assert system.counts.observations == 1
    system.observe(PAPER_Q0)                       # at the target: k readings
    assert system.counts.observations == 1 + k


class _BadPlant:
    """A plant whose observe returns what it is told."""

    def __init__(self, arm, value):
        self.name, self.dof, self.lower, self.upper = "bad", arm.dof, arm.lower, arm.upper
        self.joint_names, self.value = arm.joint_names, value

    def observe(self, q):
        return self.value


@pytest.mark.parametrize("value,match", [
    (np.zeros(2), r"shape \(2,\)"), (np.zeros((3, 1)), r"shape \(3, 1\)"),
    (np.array([0.0, np.nan, 1.0]), "non-finite"), (None, r"shape \(\)"), ("abc", "not a 3-vector"),
])
def test_bad_observation_is_a_named_error(paper_arm, paper_problem, value, match):
    system = methods.UnknownSystem(_BadPlant(paper_arm, value))
    with pytest.raises(methods.InvalidObservation, match=f"plant 'bad' returned.*{match}"):
        methods.get("newton-const").solve(paper_problem, system)


def _pose_problem(arm, seed=3, near=0.3, **kw):
    rng = np.random.default_rng(seed)
    q_t = arm.random_configuration(rng)
    T = arm.placement(q_t)
    q0 = np.clip(q_t + rng.uniform(-near, near, arm.dof), arm.lower, arm.upper)
    return methods.Problem(q0, T.translation, target_rotation=T.rotation, **kw), T


def test_pose_jacobian_by_differences_is_the_frame_jacobian(panda):
    q = 0.5 * (panda.lower + panda.upper) + 0.1
    for scheme, probe, atol in (("forward", 1e-7, 1e-5), ("central", 1e-5, 1e-8)):
        system = methods.make_system(panda, "unknown", probe=probe, scheme=scheme)
        system.observe_pose(q)
        G = system.pose_jacobian(q)
        np.testing.assert_allclose(G, panda.frame_jacobian(q), atol=atol)
        per = 7 if scheme == "forward" else 14      # forward reuses the pose observed at q
        assert system.counts.observations == 1 + per and system.counts.jacobian_updates == 1


@pytest.mark.parametrize("kind", ["unknown", "broyden"])
def test_pose_converges_on_a_noise_free_plant(panda, kind):
    problem, T = _pose_problem(panda, max_iter=300, enforce_limits=True)
    system = methods.make_system(panda, kind, probe=1e-6)
    res = methods.get("dls", damping=0.05).solve(problem, system, "pose")
    assert res.converged, res.message
    P = panda.placement(res.q)
    assert np.linalg.norm(P.translation - T.translation) < 1e-4
    assert np.linalg.norm(pin.log3(T.rotation @ P.rotation.T)) < 1e-3
    c = res.counts
    if kind == "broyden":
        assert c.jacobian_updates == 1 and c.secant_updates >= 1
    else:
        assert c.observations == 2 + c.joint_updates + 7 * c.jacobian_updates


def test_pose_on_a_noisy_plant_with_averaging(panda):
    sigma = 1e-4
    problem, T = _pose_problem(panda, seed=4, max_iter=100, enforce_limits=True, tol=1e-3,
                               rot_tol=1e-3)
    system = methods.make_system(panda, "unknown", probe=2 * np.sqrt(sigma), noise=sigma,
                                 repeats=4, seed=2)
    res = methods.get("dls", damping=0.05).solve(problem, system, "pose")
    assert res.converged, res.message
    P = panda.placement(res.q)
    assert np.linalg.norm(P.translation - T.translation) < 2e-3
    assert np.linalg.norm(pin.log3(T.rotation @ P.rotation.T)) < 2e-3
    # a rot_tol below the orientation noise floor is refused
    bad = methods.Problem(problem.q0, problem.target, target_rotation=problem.target_rotation,
                          tol=1e-3, rot_tol=1e-5)
    with pytest.raises(methods.ToleranceBelowNoise, match="rot_tol"):
        methods.get("dls").solve(bad, system, "pose")
