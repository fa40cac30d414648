"""methods.solve_many: each row is methods.solve's call with the row's seed (bit for bit, 1
and 2 threads, position and pose), the whole batch validated before any work, rows beyond
reach and the time limit, results that pickle, Ctrl-C."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import methods
import models
from methods.batch import row_seed, row_seeds

ROOT = Path(__file__).resolve().parents[1]
#: within panda's reach bound but beyond its links: no attempt converges
FAR = [0.95, 0.0, 0.333]
pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)


@pytest.fixture(scope="module")
def panda() -> models.Arm:
    return models.load_arm("panda")


def _configurations(arm: models.Arm, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return arm.lower + (arm.upper - arm.lower) * rng.random((count, arm.dof))


@pytest.fixture(scope="module")
def poses(panda) -> np.ndarray:
    """(N, 4, 4) end-frame placements at random in-limit configurations (reachable)."""
    H = []
    for q in _configurations(panda, 60, 3):
        T = panda.placement(q)
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = T.rotation, T.translation
        H.append(M)
    return np.array(H)


def _same_row(res, i, one):
    assert np.array_equal(res.q[i], one.q), i
    assert res.status[i] == one.status.value, i
    assert bool(res.converged[i]) == one.converged, i
    c = one.counts
    assert (res.restarts[i], res.joint_updates[i], res.jacobian_updates[i], res.observations[i]) == (
        c.restarts, c.joint_updates, c.jacobian_updates, c.observations), i
    assert abs(res.position_error[i] - one.error) < 1e-12


@pytest.mark.parametrize("threads", [1, 2])
def test_each_row_equals_solve_with_its_seed_position(panda, threads):
    if threads > methods.batch._threads(None):
        pytest.skip("one core")
    P = np.array([panda.fk(q) for q in _configurations(panda, 80, 1)])
    P[5] = FAR   # a row that fails every attempt: the counts of all 21 attempts
    res = methods.solve_many(panda, P, seed=7, threads=threads)
    assert res.task == "position" and res.q.shape == (80, panda.dof) and res.rotation_error is None
    for i in range(0, 80, 3):
        _same_row(res, i, methods.solve(panda, P[i], seed=row_seed(7, i)))
    assert not res.converged[5] and res.restarts[5] == 20
    assert res.converged.sum() >= 78


@pytest.mark.parametrize("threads", [1, 2])
def test_each_row_equals_solve_with_its_seed_pose(panda, poses, threads):
    if threads > methods.batch._threads(None):
        pytest.skip("one core")
    res = methods.solve_many(panda, poses, threads=threads)
    assert res.task == "pose"
    R, P = poses[:, :3, :3].copy(), poses[:, :3, 3].copy()
    again = methods.solve_many(panda, P, rotations=R, threads=threads)   # the same targets
    assert np.array_equal(res.q, again.q) and np.array_equal(res.status, again.status)
    for i in range(0, len(poses), 4):
        one = methods.solve(panda, poses[i], seed=row_seed(0, i))
        _same_row(res, i, one)
        assert abs(res.rotation_error[i] - one.rot_error) < 1e-9


def test_the_thread_count_does_not_change_any_row(panda):
    if methods.batch._threads(None) < 2:
        pytest.skip("one core")
    P = np.array([panda.fk(q) for q in _configurations(panda, 400, 2)])
    a = methods.solve_many(panda, P, threads=1)
    b = methods.solve_many(panda, P, threads=2)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.status, b.status)
    assert np.array_equal(a.observations, b.observations)


def test_given_starts_per_row_and_for_every_row(panda):
    Q = _configurations(panda, 10, 4)
    P = np.array([panda.fk(q) for q in _configurations(panda, 10, 5)])
    res = methods.solve_many(panda, P, q0=Q, restarts=0)
    for i in range(10):
        _same_row(res, i, methods.solve(panda, P[i], q0=Q[i], restarts=0, seed=row_seed(0, i)))
    one = methods.solve_many(panda, P, q0=Q[0], restarts=0)
    for i in range(10):
        _same_row(one, i, methods.solve(panda, P[i], q0=Q[0], restarts=0, seed=row_seed(0, i)))


def test_converged_rows_are_within_tol_by_pinocchio(panda, poses):
    res = methods.solve_many(panda, poses, tol=1e-5, rot_tol=1e-4)
    assert res.converged.mean() >= 0.95
    for i in np.flatnonzero(res.converged):
        T = panda.placement(res.q[i])
        assert np.linalg.norm(T.translation - poses[i, :3, 3]) < 1e-5
        assert np.linalg.norm(pin.log3(poses[i, :3, :3] @ T.rotation.T)) < 1e-4
        assert panda.within_limits(res.q[i], 1e-9)


def test_a_python_method_loops_behind_the_same_api(panda):
    P = np.array([panda.fk(q) for q in _configurations(panda, 6, 6)])
    res = methods.solve_many(panda, P, method="lm:w=0.1", restarts=3, seed=2)
    assert res.method == "lm" and res.threads == 1
    for i in range(6):
        _same_row(res, i, methods.solve(panda, P[i], method="lm:w=0.1", restarts=3, seed=row_seed(2, i)))


def test_the_vectorized_row_seeds_are_the_documented_ones():
    assert row_seeds(12345, 50).tolist() == [row_seed(12345, i) for i in range(50)]
    s = row_seeds(2 ** 63 - 1, 1000)
    assert s.min() >= 0 and len(set(s.tolist())) == 1000
    # neighbouring batch seeds do not share row streams (unlike seed + i)
    assert not set(row_seeds(0, 100).tolist()) & set(row_seeds(1, 100).tolist())


def _nothing_runs(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("work started before the batch was validated")

    monkeypatch.setattr(methods.batch, "_kernel_rows", boom)
    monkeypatch.setattr(methods.batch, "solve", boom)


@pytest.mark.parametrize("case, match", [
    ("nan target", r"targets\[4\] has non-finite"),
    ("bad 4x4", r"targets\[2\]: a 4 x 4 matrix must be homogeneous"),
    ("not a rotation", r"rotations\[3\] is not a rotation"),
    ("q0 outside", r"q0\[6\] is outside the joint limits at joint 'panda_joint1'"),
    ("q0 nan", r"q0\[1\] has non-finite"),
    ("bad SE3 list", r"targets\[2\]: target"),
    ("mixed tasks", r"targets\[1\] is a position target"),
    ("bool targets", r"targets must be real numbers"),
    ("complex rotations", r"rotations must be real numbers"),
    ("wrong q0 shape", r"q0 must be \(7,\) or \(8, 7\)"),
    ("rotations twice", r"rotations are given twice"),
    ("threads 0", r"threads must be an integer"),
    ("threads bool", r"threads must be an integer"),
    ("time_limit", r"time_limit must be a positive"),
    ("tol", r"tol must be a positive"),
    ("restarts", r"restarts must be an integer"),
])
def test_a_bad_row_is_named_by_its_index_and_nothing_runs(panda, poses, monkeypatch, case, match):
    _nothing_runs(monkeypatch)
    P = np.array([panda.fk(q) for q in _configurations(panda, 8, 7)])
    kw: dict = {}
    targets: object = P
    if case == "nan target":
        P[4, 1] = np.nan
    elif case == "bad 4x4":
        targets = poses[:8].copy()
        targets[2, 3, 0] = 0.5
    elif case == "not a rotation":
        R = np.repeat(np.eye(3)[None], 8, axis=0)
        R[3, 0, 0] = 1.1
        kw["rotations"] = R
    elif case == "q0 outside":
        Q = _configurations(panda, 8, 8)
        Q[6, 0] = panda.upper[0] + 0.1
        kw["q0"] = Q
    elif case == "q0 nan":
        Q = _configurations(panda, 8, 8)
        Q[1, 3] = np.inf
        kw["q0"] = Q
    elif case == "bad SE3 list":
        targets = [pin.SE3(H[:3, :3], H[:3, 3]) for H in poses[:4]]
        targets[2] = "eye"
    elif case == "mixed tasks":
        targets = [poses[0], P[1]]
    elif case == "bool targets":
        targets = P > 0
    elif case == "complex rotations":
        kw["rotations"] = np.repeat(np.eye(3)[None], 8, axis=0) * (1 + 0j)
    elif case == "wrong q0 shape":
        kw["q0"] = np.zeros((8, 6))
    elif case == "rotations twice":
        targets, kw["rotations"] = poses[:8], poses[:8, :3, :3]
    elif case == "threads 0":
        kw["threads"] = 0
    elif case == "threads bool":
        kw["threads"] = True
    elif case == "time_limit":
        kw["time_limit"] = -1.0
    elif case == "tol":
        kw["tol"] = float("nan")
    elif case == "restarts":
        kw["restarts"] = 10 ** 10
    with pytest.raises(methods.InvalidProblem, match=match):
        methods.solve_many(panda, targets, **kw)


def test_a_row_beyond_reach_is_marked_not_raised(panda):
    P = np.array([[0.4, 0.2, 0.5], [400.0, 200.0, 500.0], [0.3, -0.2, 0.6]])   # row 1 in mm
    with pytest.raises(methods.OutOfReach):
        methods.solve(panda, P[1])
    res = methods.solve_many(panda, P)
    assert list(res.status) == ["converged", "out_of_reach", "converged"]
    assert not res.converged[1] and res.joint_updates[1] == 0 and np.isinf(res.position_error[1])
    assert np.all(np.isfinite(res.q))


def test_the_time_limit_ends_a_batch_and_keeps_the_rows_done(panda):
    P = np.array([FAR] * 40)
    P[0] = [0.4, 0.2, 0.5]
    t0 = time.perf_counter()
    res = methods.solve_many(panda, P, restarts=10 ** 6, time_limit=0.3, threads=1)
    took = time.perf_counter() - t0
    assert took < 2.0
    assert res.status[0] == "converged"
    assert set(res.status[1:]) == {"time_limit"}
    assert not res.converged[1:].any() and np.all(np.isfinite(res.q))
    assert res.joint_updates[1] > 0   # the row cut mid-solve keeps its counts


def test_batch_results_pickle_and_have_a_frame(panda):
    P = np.array([panda.fk(q) for q in _configurations(panda, 5, 9)])
    res = methods.solve_many(panda, P)
    back = pickle.loads(pickle.dumps(res))
    assert np.array_equal(back.q, res.q) and list(back.status) == list(res.status)
    df = res.frame()
    assert len(df) == 5 == len(res)
    assert {"status", "converged", "position_error", "joint_updates", "seed", "q_panda_joint1"} <= set(df)
    assert res.success == 1.0
    empty = methods.solve_many(panda, np.empty((0, 3)))
    assert len(empty) == 0 and empty.q.shape == (0, panda.dof)


SIGINT_SCRIPT = """
import time
import numpy as np
import methods
methods.solve_many("panda", np.array([[0.4, 0.2, 0.5]]))   # compiled or loaded
print("ready", flush=True)
try:
    methods.solve_many("panda", np.array([{far}] * 8), restarts=10**9)
except KeyboardInterrupt:
    print(f"interrupted {{time.clock_gettime(time.CLOCK_MONOTONIC):.6f}}", flush=True)
    raise
"""


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a subprocess")
def test_ctrl_c_ends_a_batch_with_a_billion_restarts_within_2_s():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", SIGINT_SCRIPT.format(far=FAR)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        time.sleep(0.5)   # inside the compiled loop
        assert proc.poll() is None
        t0 = time.clock_gettime(time.CLOCK_MONOTONIC)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "KeyboardInterrupt" in err, err
    took = float(out.split("interrupted")[1]) - t0
    assert took < 2.0, f"the batch ended {took:.2f} s after SIGINT"


def test_the_batch_bench_prints_every_row_with_its_ratio():
    pytest.importorskip("roboticstoolbox")
    from study.bench.batch import REFERENCE, bench_batch, format_batch

    df = bench_batch("panda", "position", targets=30, repeats=1)
    rows = list(df["row"])
    assert rows[:3] == [REFERENCE, "solve loop", "solve_many/1"]
    assert df.loc[df["row"] == REFERENCE, "ratio"].item() == 1.0
    assert (df["success_rate"] >= 0.9).all() and (df["targets_per_s"] > 0).all()
    assert "solve_many/1" in format_batch(df)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork")
def test_a_process_may_fork_after_a_one_thread_batch():
    script = (
        "import os, numpy as np, methods\n"
        "P = np.array([[0.4, 0.2, 0.5]] * 20)\n"
        "assert methods.solve_many('panda', P, threads=1).converged.all()\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    os._exit(0 if methods.solve_many('panda', P, threads=1).converged.all() else 3)\n"
        "_, st = os.waitpid(pid, 0)\n"
        "print('child', os.waitstatus_to_exitcode(st))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr
    assert "child 0" in out.stdout, (out.stdout, out.stderr)


@pytest.mark.parametrize("bad", ["reflection", "shear", "scale"])
def test_the_rotation_check_names_the_first_bad_row_as_numpy_would(bad):
    """The elementwise check (six column dot products, det by the triple product) against
    numpy's R^T R and det on the same rows: the first row either refutes is the one named."""
    from scipy.spatial.transform import Rotation

    R = Rotation.random(50, random_state=3).as_matrix()
    for i in (17, 31):
        if bad == "reflection":
            R[i] = R[i] @ np.diag([1.0, 1.0, -1.0])
        elif bad == "shear":
            R[i, 0, 1] += 3e-6
        else:
            R[i] *= 1 + 2e-6
    dev = np.abs(np.einsum("nki,nkj->nij", R, R) - np.eye(3)).max(axis=(1, 2))
    ref = (dev > 1e-6) | ~(np.linalg.det(R) > 0)
    assert np.flatnonzero(ref).tolist() == [17, 31]
    with pytest.raises(methods.InvalidProblem, match=r"rotations\[17\] is not a rotation"):
        methods.batch._check_rotations(R, "rotations")
    methods.batch._check_rotations(Rotation.random(50, random_state=4).as_matrix(), "rotations")
