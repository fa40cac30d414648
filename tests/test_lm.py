"""lm: error-dependent damping of the Sugihara and Chan-Lawrence variants."""

from __future__ import annotations

import numpy as np
import pytest

import methods

from .conftest import PAPER_Q0, PAPER_TARGET


@pytest.mark.parametrize("variant,w,w_n", [("sugihara", 0.5, 1e-2), ("chan-lawrence", 2.0, 1e-2)])
def test_one_step_is_the_closed_form(paper_arm, variant, w, w_n):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-6, max_iter=1)
    m = methods.get("lm", variant=variant, w=w, w_n=w_n, alpha=0.9)
    res = m.solve(problem, methods.make_system(paper_arm))
    G = paper_arm.jacobian(PAPER_Q0)
    f = PAPER_TARGET - paper_arm.fk(PAPER_Q0)
    E = 0.5 * f @ f
    lam = w * E + (w_n if variant == "sugihara" else 0.0)
    assert np.isclose(m.damping(f), lam)
    expected = 0.9 * np.linalg.solve(G.T @ G + lam * np.eye(4), G.T @ f)
    np.testing.assert_allclose(res.trace_q[1] - PAPER_Q0, expected, atol=1e-12)


def test_damping_shrinks_with_the_error():
    f = np.array([0.3, -0.4, 0.0])   # E = 0.125 m^2
    assert np.isclose(methods.get("lm", w=2.0, w_n=1e-3).damping(f), 0.25 + 1e-3)
    assert np.isclose(methods.get("lm", variant="chan-lawrence", w=2.0).damping(f), 0.25)
    assert methods.get("lm", variant="chan-lawrence").damping(np.zeros(3)) == 0.0
    assert methods.get("lm").damping(np.zeros(3)) == pytest.approx(methods.lm.W_N_DEFAULT)


@pytest.mark.parametrize("variant", ["sugihara", "chan-lawrence"])
@pytest.mark.parametrize("kind", ["known", "unknown"])
def test_converges_fast(paper_arm, variant, kind):
    problem = methods.Problem(PAPER_Q0, PAPER_TARGET, tol=1e-8)
    res = methods.get("lm", variant=variant).solve(problem, methods.make_system(paper_arm, kind))
    assert res.converged and res.counts.joint_updates < 20
    e = np.linalg.norm(PAPER_TARGET - res.trace_r, axis=1)
    assert np.all(np.diff(e) < 0)          # the error falls at every step


def test_invalid_variant_and_weights():
    with pytest.raises(methods.InvalidParameter, match="variant"):
        methods.get("lm", variant="nakamura")
    with pytest.raises(methods.InvalidParameter, match="w_n"):
        methods.get("lm", w_n=0.0)
