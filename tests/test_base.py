"""The shared numerical pieces: the pseudo-inverse step (eq. 12) and its Cholesky solve."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from methods.base import SingularJacobian, pinv_step, solve_spd
from methods.dls import damped_step


@settings(max_examples=60, deadline=None)
@given(arrays(float, (3, 7), elements=st.floats(-2, 2)), arrays(float, 3, elements=st.floats(-1, 1)))
def test_pinv_step_equals_numpy_pinv(G, f):
    if np.linalg.svd(G, compute_uv=False)[-1] < 1e-3:   # keep to well-conditioned G
        return
    np.testing.assert_allclose(pinv_step(G, f), np.linalg.pinv(G) @ f, atol=1e-8)


def test_damped_step_equals_the_normal_equations():
    rng = np.random.default_rng(1)
    G, f, lam2 = rng.normal(size=(3, 7)), rng.normal(size=3), 0.3
    expected = np.linalg.solve(G.T @ G + lam2 * np.eye(7), G.T @ f)
    np.testing.assert_allclose(damped_step(G, f, lam2), expected, atol=1e-10)


@pytest.mark.parametrize("where", ["diagonal", "off-diagonal", "rhs", "inf rhs"])
def test_non_finite_input_raises_instead_of_returning_nan(where):
    A, b = np.diag([2.0, 3.0, 4.0]), np.ones(3)
    if where == "diagonal":
        A[1, 1] = np.nan
    elif where == "off-diagonal":
        A[0, 2] = A[2, 0] = np.nan
    elif where == "rhs":
        b[1] = np.nan
    else:
        b[0] = np.inf
    with pytest.raises(SingularJacobian):
        solve_spd(A, b)


def test_rank_deficient_jacobian_is_singular():
    G = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [1.0, 1.0, 0, 0]])   # rank 2
    with pytest.raises(SingularJacobian, match="singular"):
        pinv_step(G, np.ones(3))
