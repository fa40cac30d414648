"""methods.linalg: the fixed-order small linear algebra agrees with numpy/LAPACK within
rounding, sums in the documented order, and its compiled loops and Python twins give the
same bits (so neither fuses nor reorders); Cholesky fails where LAPACK's dpotrf fails."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import lapack

import methods
from methods import linalg
from methods.base import SingularJacobian, pinv_step, solve_spd, spd_step

SHAPES = [(1, 1), (3, 1), (3, 4), (3, 7), (6, 7), (6, 6), (2, 5)]


def _cases(seed=0, count=40):
    rng = np.random.default_rng(seed)
    for k in range(count):
        m, n = SHAPES[k % len(SHAPES)]
        G = rng.normal(size=(m, n)) * 10.0 ** rng.uniform(-3, 2)
        if k % 3 == 1:
            G = np.asfortranarray(G)        # Pinocchio's Jacobians are column-major
        if k % 3 == 2:
            G = np.vstack([G, G])[::2]      # a strided view
        yield G, rng.normal(size=m), rng.normal(size=n), rng.normal(size=(n, 4))


def _bits(value):
    parts = value if isinstance(value, tuple) else (value,)
    return [np.asarray(p, float).tobytes() for p in parts]


def test_routines_agree_with_numpy():
    for G, f, x, B in _cases():
        np.testing.assert_allclose(linalg.dot(x, x), x @ x, rtol=1e-13)
        np.testing.assert_allclose(linalg.norm(f), np.linalg.norm(f), rtol=1e-13)
        np.testing.assert_allclose(linalg.matvec(G, x), G @ x, rtol=1e-12, atol=1e-12 * np.abs(G).max())
        np.testing.assert_allclose(linalg.rmatvec(G, f), G.T @ f, rtol=1e-12, atol=1e-12 * np.abs(G).max())
        np.testing.assert_allclose(linalg.matmul(G, B), G @ B, rtol=1e-12, atol=1e-12 * np.abs(G).max())
        np.testing.assert_allclose(linalg.matmul(G, G.T), G @ G.T, rtol=1e-12, atol=1e-12 * (G * G).sum())
        A = linalg.gram(G)
        np.testing.assert_allclose(A, G @ G.T, rtol=1e-12, atol=1e-12 * (G * G).sum())
        assert np.array_equal(A, A.T)
        At = linalg.gram_t(G)
        np.testing.assert_allclose(At, G.T @ G, rtol=1e-12, atol=1e-12 * (G * G).sum())
        assert np.array_equal(At, At.T)
        lam = 0.1 * float((G * G).sum())
        M = G @ G.T + lam * np.eye(G.shape[0])
        sol, info, lo, hi = linalg.cholesky_solve(G @ G.T, f, lam)
        assert info == 0
        np.testing.assert_allclose(sol, np.linalg.solve(M, f), rtol=1e-9)
        d = np.diag(np.linalg.cholesky(M))
        np.testing.assert_allclose([lo, hi], [d.min(), d.max()], rtol=1e-12)
        dq = spd_step(G, f, lam)
        np.testing.assert_allclose(dq, G.T @ np.linalg.solve(M, f), rtol=1e-9, atol=1e-12)


def _sequential(values):
    s = 0.0
    for v in values:
        s += v
    return s


def test_sums_run_in_increasing_index_order():
    # 1e-16 is lost when added to 1 one term at a time, kept when the small terms come first
    a = np.array([1.0] + [1e-16] * 8 + [-1.0])
    ones = np.ones_like(a)
    forward, backward = _sequential(a.tolist()), _sequential(a[::-1].tolist())
    assert forward != backward
    assert linalg.dot(a, ones) == forward == 0.0
    assert linalg.dot(a[::-1], ones) == backward
    assert linalg.matvec(a[None, :], ones)[0] == forward
    assert linalg.rmatvec(a[:, None], ones)[0] == forward
    # no fused multiply-add: e*e rounds (losing 2^-60) before -(1 + 2^-29) is added
    e, c = 1.0 + 2.0 ** -30, -(1.0 + 2.0 ** -29)
    assert e * e + c == 0.0
    assert linalg.dot(np.array([c, e]), np.array([1.0, e])) == 0.0
    assert linalg.matmul(np.array([[c, e]]), np.array([[1.0], [e]]))[0, 0] == 0.0


@pytest.mark.skipif(not linalg.COMPILED, reason="numba is not available: only the Python twins run")
def test_compiled_loops_and_python_twins_give_the_same_bits():
    for G, f, x, B in _cases(seed=1, count=60):
        lam = 0.05 * float((G * G).sum())
        calls = {
            "dot": (x, x), "norm": (f,), "matvec": (G, x), "rmatvec": (G, f), "matmul": (G, B),
            "gram": (G,), "gram_t": (G,), "cholesky_solve": (linalg.gram(G), f, lam),
            "spd_step": (G, f, lam),
        }
        for name, args in calls.items():
            assert _bits(getattr(linalg, "_" + name)(*args)) == _bits(linalg.PYTHON[name](*args)), name


@pytest.mark.parametrize("m", [1, 2, 3, 6])
def test_cholesky_fails_where_lapack_fails(m):
    rng = np.random.default_rng(m)
    for k in range(m):
        Q = np.linalg.qr(rng.normal(size=(m, m)))[0]
        eig = np.abs(rng.normal(size=m)) + 0.5
        eig[k] = -0.3                                  # indefinite
        A = Q @ np.diag(eig) @ Q.T
        A = 0.5 * (A + A.T)
        info_lapack = lapack.dpotrf(A, lower=1)[1]
        assert info_lapack > 0
        _, info, _, _ = linalg.cholesky_solve(A, np.ones(m))
        assert info == info_lapack
        with pytest.raises(SingularJacobian, match=f"Cholesky fails at pivot {info_lapack}"):
            solve_spd(A, np.ones(m))
    A = np.eye(m)
    A[-1, -1] = np.nan
    assert linalg.cholesky_solve(A, np.ones(m))[1] == m


def test_singular_and_non_finite_are_named():
    G = np.array([[1.0, 0.0, 0.0], [1.0, 1e-7, 0.0], [0.0, 0.0, 1.0]])
    with pytest.raises(SingularJacobian, match="numerically singular"):
        pinv_step(G, np.ones(3))
    with pytest.raises(SingularJacobian, match="non-finite"):
        pinv_step(np.eye(3), np.array([1.0, np.inf, 0.0]))
    with pytest.raises(SingularJacobian, match="non-finite"):
        solve_spd(np.diag([1.0, np.inf, 1.0]), np.ones(3))


_SOLVES = """
import json, sys
import numpy as np
import methods, models
from methods import linalg
arm = models.load_arm("paper")
out = {"compiled": linalg.COMPILED}
for name, kind in (("newton-adaptive", "known"), ("lm", "broyden"), ("corridor-qp", "unknown")):
    p = methods.Problem(np.radians([30.0, 45.0, 30.0, 15.0]), [2.0, 1.5, 1.0], tol=1e-3,
                        max_iter=300)
    res = methods.get(name).solve(p, methods.make_system(arm, kind))
    out[name] = [res.status.value, res.counts.joint_updates, res.q.tobytes().hex(),
                 res.trace_r.tobytes().hex()]
json.dump(out, sys.stdout)
"""


def _solves(env_extra):
    env = dict(os.environ, **env_extra)
    proc = subprocess.run([sys.executable, "-c", _SOLVES], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.skipif(not linalg.COMPILED, reason="numba is not available: nothing to compare with")
def test_solves_without_numba_give_the_same_bits():
    with_numba = _solves({linalg.NO_NUMBA_ENV: "0"})
    without = _solves({linalg.NO_NUMBA_ENV: "1"})
    assert with_numba.pop("compiled") and not without.pop("compiled")
    assert with_numba == without
    assert methods.linalg is linalg


@pytest.mark.skipif(not linalg.COMPILED, reason="numba is not available: nothing compiles")
def test_a_routine_that_calls_others_compiles_first_in_a_fresh_cache(tmp_path):
    """Each routine compiles on its first call; spd_step's loop calls gram, cholesky_solve and
    rmatvec, so in a process with an empty cache (numba's NUMBA_CACHE_DIR pointed at a fresh
    folder) spd_step called first must compile those first (and give the Python twin's bits)."""
    code = ("import numpy as np\n"
            "from methods import linalg\n"
            "G = np.array([[1.0, 2.0, 0.5], [0.0, 1.0, 3.0]])\n"
            "f = np.array([0.3, -1.2])\n"
            "a, b = linalg._spd_step(G, f, 1e-3), linalg.PYTHON['spd_step'](G, f, 1e-3)\n"
            "assert a[0].tobytes() == b[0].tobytes() and a[1:] == b[1:], (a, b)\n"
            "print('ok', type(linalg._gram).__name__)\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["ok", "CPUDispatcher"], proc.stdout


def test_the_models_fixed_order_helpers_give_linalgs_bits():
    """models.fixed_order (models must not import methods) follows linalg's order of
    operations: the same bits on random 3-vectors and 3 x 3 matrices."""
    from models import fixed_order

    rng = np.random.default_rng(3)
    for _ in range(500):
        A, B, x = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.normal(size=3)
        assert fixed_order.norm(x) == linalg.norm(x)
        assert fixed_order.matvec(A, x).tobytes() == linalg.matvec(A, x).tobytes()
        assert fixed_order.matmul(A, B).tobytes() == linalg.matmul(A, B).tobytes()


def test_models_never_import_methods():
    """Data flows models -> methods: loading, perturbing and observing an arm with rotation
    noise imports nothing of methods."""
    code = ("import sys, numpy as np, models\n"
            "true = models.perturbed_arm('panda', 1e-3, 0.2, seed=1)\n"
            "p = models.Plant(true, noise=1e-3, rot_noise=1e-3, seed=0)\n"
            "p.observe_pose(np.zeros(true.dof))\n"
            "print(sorted(m for m in sys.modules if m == 'methods' or m.startswith('methods.')))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]", proc.stdout
