"""The compiled tick's step (methods.track._jit.box_lsq): the exact minimiser of the
box-constrained damped least squares ||G ds - e||^2 + lam ||ds||^2, lo <= ds <= hi, against
an independent solver (scipy's bounded-variable least squares on the stacked system
[G; sqrt(lam) I] ds = [e; 0]) and against the closed form where no bound is active."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from methods.track import compiled

pytestmark = pytest.mark.skipif(bool(compiled.UNAVAILABLE), reason=compiled.UNAVAILABLE or "")
lsq_linear = pytest.importorskip("scipy.optimize").lsq_linear


def box_lsq(G: np.ndarray, e: np.ndarray, lam: float, lo: np.ndarray, hi: np.ndarray,
            rounds: int | None = None) -> tuple[np.ndarray, int]:
    """The compiled solver with its scratch (as the tick lays it out: 6-row A and L); rounds
    None: the exact step's."""
    from methods.track import _jit

    m, n = G.shape
    ds, act, z = np.zeros(n), np.zeros(n), np.zeros(n)
    rest, y = np.zeros(6), np.zeros(6)
    A, L = np.zeros((6, 6)), np.zeros((6, 6))
    rounds = _jit.release_rounds(n) if rounds is None else rounds
    held = _jit.box_lsq(np.ascontiguousarray(G), np.ascontiguousarray(e), m, float(lam), lo, hi, ds,
                        act, z, rest, A, y, L, rounds)
    return ds, int(held)


def reference(G, e, lam, lo, hi) -> np.ndarray:
    n = G.shape[1]
    Ga = np.vstack([G, np.sqrt(lam) * np.eye(n)])
    ea = np.concatenate([e, np.zeros(n)])
    return lsq_linear(Ga, ea, bounds=(lo, hi), method="bvls", tol=1e-14, lsmr_tol=None).x


def objective(G, e, lam, x) -> float:
    r = G @ x - e
    return float(r @ r + lam * x @ x)


def greedy(G, e, lam, lo, hi) -> np.ndarray:
    """The former step: clamp the joints that leave the box, re-solve the others, never release."""
    n = G.shape[1]
    free, x = np.ones(n, bool), np.zeros(n)
    for _ in range(n + 1):
        Gf = G[:, free]
        r = e - G[:, ~free] @ x[~free]
        x[free] = Gf.T @ np.linalg.solve(Gf @ Gf.T + lam * np.eye(G.shape[0]), r)
        out = free & ((x < lo) | (x > hi))
        if not out.any():
            break
        x[out] = np.clip(x[out], lo[out], hi[out])
        free &= ~out
    return np.clip(x, lo, hi)


def problem(rng: np.random.Generator, m: int, n: int, lam: float):
    G = rng.normal(size=(m, n))
    lo = rng.uniform(-1.0, 0.5, n)          # a box that may or may not hold 0 (the acceleration bound)
    hi = lo + rng.uniform(0.01, 1.5, n)
    e = G @ rng.normal(0.0, 2.0, n)         # mostly beyond the box: bounds active
    return G, e, lo, hi


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**31), m=st.integers(1, 6), n=st.integers(2, 7),
       log_lam=st.floats(-8.0, -1.0))
def test_box_lsq_equals_bounded_least_squares(seed, m, n, log_lam):
    lam = 10.0 ** log_lam
    G, e, lo, hi = problem(np.random.default_rng(seed), m, n, lam)
    ds, held = box_lsq(G, e, lam, lo, hi)
    ref = reference(G, e, lam, lo, hi)
    assert np.all(ds >= lo) and np.all(ds <= hi)
    assert objective(G, e, lam, ds) <= objective(G, e, lam, ref) * (1 + 1e-9) + 1e-15
    assert np.allclose(ds, ref, rtol=0, atol=1e-7)          # strictly convex: one minimiser
    at_bound = np.isclose(ds, lo, rtol=0, atol=1e-12) | np.isclose(ds, hi, rtol=0, atol=1e-12)
    assert held <= n and held <= int(at_bound.sum())


def test_box_lsq_releases_a_joint_the_greedy_clamp_keeps():
    """Both joints of the unconstrained step (1.2, 3) leave ds <= 1; with joint 2 held at 1 the
    coupling -0.5 pulls joint 1 back inside (0.2): the optimum releases it, the greedy clamp
    keeps it at 1."""
    G = np.array([[1.0, -0.5], [0.0, np.sqrt(0.75)]])      # G^T G = [[1, -0.5], [-0.5, 1]]
    e = G @ np.array([1.2, 3.0])
    lo, hi, lam = np.full(2, -1.0), np.full(2, 1.0), 1e-9
    ds, held = box_lsq(G, e, lam, lo, hi)
    old = greedy(G, e, lam, lo, hi)
    assert np.allclose(old, [1.0, 1.0])
    assert held == 1 and ds[1] == 1.0 and 0.1 < ds[0] < 0.3
    assert np.allclose(ds, reference(G, e, lam, lo, hi), atol=1e-9)
    assert objective(G, e, lam, ds) < objective(G, e, lam, old) - 0.1


def test_seeded_problems_need_releases_and_are_solved():
    """The random problems of the property test include many where the greedy clamp is not the
    optimum (a joint must be released): the solver is exact on every one."""
    rng = np.random.default_rng(7)
    worse = 0
    for _ in range(300):
        m, n = int(rng.integers(1, 7)), int(rng.integers(2, 8))
        lam = 10.0 ** rng.uniform(-8, -1)
        G, e, lo, hi = problem(rng, m, n, lam)
        ds, _ = box_lsq(G, e, lam, lo, hi)
        ref = reference(G, e, lam, lo, hi)
        assert np.allclose(ds, ref, rtol=0, atol=1e-7)
        f = objective(G, e, lam, ref)
        old = greedy(G, e, lam, lo, hi)
        worse += objective(G, e, lam, old) > f * (1 + 1e-6) + 1e-12
        start, _ = box_lsq(G, e, lam, lo, hi, rounds=0)      # no release: the greedy clamp
        assert np.allclose(start, old, rtol=0, atol=1e-7)
    assert worse >= 30


def test_box_lsq_inside_the_box_is_the_damped_step():
    """No bound active: the closed form G^T (G G^T + lam I)^-1 e, nothing held."""
    rng = np.random.default_rng(11)
    for m, n in ((3, 7), (6, 7), (6, 6), (3, 3)):
        G = rng.normal(size=(m, n))
        e = rng.normal(size=m) * 1e-2
        lam = 1e-6
        x = G.T @ np.linalg.solve(G @ G.T + lam * np.eye(m), e)
        ds, held = box_lsq(G, e, lam, x - 1.0, x + 1.0)
        assert held == 0
        assert np.allclose(ds, x, rtol=1e-10, atol=1e-14)


def test_box_lsq_fewer_free_joints_than_rows_and_no_damping():
    """lam = 0 on a pose (6 rows) with 4 joints held: the |F| x |F| system (the m x m one is
    singular there); the least-squares answer of the free joints."""
    rng = np.random.default_rng(12)
    G = rng.normal(size=(6, 7))
    e = G @ rng.normal(size=7)
    lo, hi = np.full(7, -0.05), np.full(7, 0.05)
    lo[:3], hi[:3] = -10.0, 10.0
    ds, _ = box_lsq(G, e, 0.0, lo, hi)
    ref = reference(G, e, 1e-12 * max(float(np.sum(G * G)), 1.0), lo, hi)
    assert np.all(np.isfinite(ds))
    assert np.allclose(ds, ref, atol=1e-6)
