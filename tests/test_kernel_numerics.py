"""The kernel's own numerics against independent ones: its sine and cosine against the library's,
the 6-row step written out in scalars against the loops it replaces (bit for bit) and against
numpy, the 3-row step (Cramer's rule) against the L D L^T factor of those loops and numpy."""

from __future__ import annotations

import numpy as np
import pytest

import methods

pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)


@pytest.fixture(scope="module")
def jit():
    from methods.kernel.cache import load

    return load()


@pytest.mark.parametrize("span", [1e-6, 1.0, np.pi, 10.0, 1e3, 9e4])
def test_sincos_within_one_ulp_of_the_library(jit, span):
    x = np.random.default_rng(3).uniform(-span, span, 20_000)
    got = np.array([jit.sincos(v) for v in x])
    # one ulp of a value in [-1, 1] is at most 2.2e-16
    np.testing.assert_allclose(got[:, 0], np.sin(x), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(got[:, 1], np.cos(x), rtol=0, atol=2.3e-16)


def test_sincos_at_quadrant_points_beyond_its_range_and_non_finite(jit):
    assert jit.sincos(0.0) == (0.0, 1.0)
    for k in range(-8, 9):   # multiples of pi / 2: sin^2 + cos^2 = 1 and the right signs
        s, c = jit.sincos(k * np.pi / 2)
        assert abs(s - np.sin(k * np.pi / 2)) < 1e-15 and abs(c - np.cos(k * np.pi / 2)) < 1e-15
    for x in (2e5, -3e7, 1e300):   # beyond SINCOS_RANGE: the library's own numbers
        assert jit.sincos(x) == (np.sin(x), np.cos(x))
    for x in (np.nan, np.inf, -np.inf):
        assert all(np.isnan(jit.sincos(x)))


def test_step6_is_spd_step_and_solves_the_damped_system(jit):
    rng = np.random.default_rng(5)
    for n in (6, 7, 9):
        for _ in range(200):
            G = rng.standard_normal((6, n))
            f = rng.standard_normal(6)
            lam = 10.0 ** rng.uniform(-8, 0)
            a, b = np.empty(n), np.empty(n)
            ok_a = jit.step6(G, f, lam, 0.7, a)
            ok_b = jit.spd_step(G, f, 6, lam, 0.7, np.empty((6, 6)), np.empty(6), b)
            assert ok_a and ok_b
            assert np.array_equal(a, b)   # the same operations in the same order
            ref = 0.7 * G.T @ np.linalg.solve(G @ G.T + lam * np.eye(6), f)
            np.testing.assert_allclose(a, ref, rtol=1e-8, atol=1e-10)
    G = np.zeros((6, 7))   # singular: refused, dq untouched
    dq = np.full(7, 3.0)
    assert not jit.step6(G, np.ones(6), 0.0, 1.0, dq) and (dq == 3.0).all()


def test_step3_solves_the_damped_system_as_the_factor_loops_do(jit):
    rng = np.random.default_rng(6)
    for n in (3, 6, 7, 9):
        for _ in range(300):
            G = rng.standard_normal((3, n)) * 10.0 ** rng.uniform(-2, 1)
            f = rng.standard_normal(6)
            lam = 10.0 ** rng.uniform(-10, 0)
            a, b = np.empty(n), np.empty(n)
            ok_a = jit.step3(G, f, lam, 0.7, a)
            ok_b = jit.spd_step(G, f, 3, lam, 0.7, np.empty((6, 6)), np.empty(6), b)
            assert ok_a == ok_b
            if ok_a:
                np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-14 * np.abs(b).max())
                ref = 0.7 * G.T @ np.linalg.solve(G @ G.T + lam * np.eye(3), f[:3])
                np.testing.assert_allclose(a, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
    # the singular test on the same pivots: a rank-2 G refused undamped, solved damped; a
    # pivot ratio each side of SINGULAR_RCOND decided as the factor loops decide it
    G = np.array([[1.0, 0.0, 0.0, 0.5], [0.0, 1.0, 0.0, 0.5], [1.0, 1.0, 0.0, 1.0]])
    dq = np.empty(4)
    assert not jit.step3(G, np.ones(6), 0.0, 1.0, dq)
    assert jit.step3(G, np.ones(6), 1e-3, 1.0, dq)
    for scale in (0.5e-6, 2e-6):   # pivots 1, 1, scale^2: ratio scale^2 vs 1e-12
        G = np.diag([1.0, 1.0, scale])
        ok_b = jit.spd_step(G, np.ones(6), 3, 0.0, 1.0, np.empty((6, 6)), np.empty(6), np.empty(3))
        assert jit.step3(G, np.ones(6), 0.0, 1.0, np.empty(3)) == ok_b == (scale > 1e-6)
    assert not jit.step3(np.zeros((3, 7)), np.ones(6), 0.0, 1.0, np.empty(7))


def test_placements_in_multiples_of_a_right_angle_are_packed_as_signed_permutations():
    import pinocchio as pin

    import models
    from methods.kernel.chain import build_chain, signed_permutation

    R = pin.rpy.rpyToMatrix(np.pi / 2, 0.0, -np.pi / 2)   # entries such as 6e-17
    B = signed_permutation(R)
    assert B is not None and np.abs(B - R).max() < 1e-15 and set(np.unique(B)) <= {-1.0, 0.0, 1.0}
    assert signed_permutation(pin.rpy.rpyToMatrix(1.5708, 0.0, 0.0)) is None   # not a right angle
    assert signed_permutation(-np.eye(3)) is None                              # not a rotation
    jf, ji, endT = build_chain(models.load_arm("panda")).arrays()
    assert (ji[1:, 3] == 2).all()   # panda's joints 2-7: rpy of +-pi/2 (FK against Pinocchio: test_kernel)
