"""The reachability map (study.reach): kinematics against Pinocchio, the recall check on a
coarse grid, resume after a kill, named errors for bad arguments."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import models
from study.reach import ReachConfig, ReachError, build, recall, render
from study.reach import output
from study.reach.grid import Grid, GridError
from study.reach.workdir import WORK_FOLDER
from study.reach.kinematics import BatchFK, manipulability, manipulability_pinocchio, uniform_rotations

ROOT = Path(__file__).resolve().parents[1]
#: a coarse map: 20 cm voxels, 6 orientations, few samples (so that the IK flood has work)
COARSE = ReachConfig(arm="panda", voxel=0.2, orientations=6, samples=4000, check_samples=0)


@pytest.mark.parametrize("name", ["panda", "ur5", "paper", "kinova"])
def test_batch_fk_equals_pinocchio(name):
    arm = models.load_arm(name)
    fk = BatchFK(arm)
    Q = np.random.default_rng(3).uniform(arm.lower, arm.upper, (40, arm.dof))
    ps = fk.poses(Q, jacobian=True)
    P, R, W = fk.fast(Q)
    for i, q in enumerate(Q):
        T = arm.placement(q)
        J = arm.frame_jacobian(q)
        assert np.allclose(ps.p[i], T.translation, atol=1e-12)
        assert np.allclose(ps.R[i], T.rotation, atol=1e-12)
        assert np.allclose(ps.J[i], J, atol=1e-12)
        assert np.allclose(P[i], T.translation, atol=1e-12)
        assert np.allclose(R[i], T.rotation, atol=1e-12)
    wp = manipulability_pinocchio(arm, Q)
    assert np.allclose(manipulability(ps.J), wp, rtol=1e-9, atol=1e-12)
    assert np.allclose(W, wp, rtol=1e-9, atol=1e-12)


def test_manipulability_closed_form():
    # a diagonal J: sqrt(det(J J^T)) is the product of the diagonal; a rank-deficient J gives 0
    J = np.zeros((2, 6, 7))
    J[0, np.arange(6), np.arange(6)] = [1.0, 2.0, 3.0, 0.5, 0.25, 4.0]
    J[1, :, 0] = 1.0
    assert np.allclose(manipulability(J), [1 * 2 * 3 * 0.5 * 0.25 * 4, 0.0])


def test_uniform_rotations():
    R = uniform_rotations(20000, 5)
    assert np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(R), 1.0)
    # Haar measure: E[R] = 0 and the angle's density (1 - cos t) / pi, so E[cos t] = -1/2
    assert np.abs(R.mean(axis=0)).max() < 0.03
    cos_t = (np.trace(R, axis1=1, axis2=2) - 1) / 2
    assert abs(cos_t.mean() + 0.5) < 0.02
    assert np.array_equal(uniform_rotations(7, 5), uniform_rotations(7, 5))
    assert not np.array_equal(uniform_rotations(7, 5), uniform_rotations(7, 6))


def test_grid_geometry():
    g = Grid(np.array([0.1, -0.2, 0.3]), 0.1, 0.45)
    P = np.random.default_rng(0).uniform(-0.35, 0.35, (500, 3)) + g.center
    P = P[np.linalg.norm(P - g.center, axis=1) <= 0.45]
    s = g.locate(P)
    assert (s >= 0).all()
    assert g.contains(s, P, 0.0).all()
    # beyond reach: every corner-nearest point of a skipped voxel is farther than the radius
    c = g.center + g.voxel * (np.indices((g.side,) * 3).reshape(3, -1).T - g.m)
    far = np.setdiff1d(np.arange(g.side ** 3), g.flat)
    near = np.linalg.norm(np.maximum(np.abs(c[far] - g.center) - 0.05, 0), axis=1)
    assert (near > 0.45).all()
    nb = g.neighbours(np.array([g.slot[(g.m * g.side + g.m) * g.side + g.m]]))
    assert (nb >= 0).sum() == 26
    with pytest.raises(GridError, match="voxel"):
        Grid(np.zeros(3), 0.0, 1.0)
    with pytest.raises(GridError, match="larger voxel"):
        Grid(np.zeros(3), 1e-4, 1.0)


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    folder = tmp_path_factory.mktemp("reach")
    return build(COARSE, folder, jobs=1, progress=False), folder


def test_recall_on_a_coarse_grid(coarse):
    m, _ = coarse
    arm = models.load_arm("panda")
    hit, ok = recall(arm, m.grid, m.reachable, 200_000, 99)
    assert hit > 100 and ok / hit >= 0.995
    # the sampling alone (4000 configurations) misses voxels: the flood had to find them
    assert ((m.evidence == 1).sum()) < m.reachable.sum()
    sampled = m.evidence == 1
    assert recall(arm, m.grid, sampled, 200_000, 99)[1] / hit < 0.995
    # every reachable voxel's q: in limits, Pinocchio's FK in the voxel's cube
    rv = np.flatnonzero(m.reachable)
    for v, q in zip(rv, m.q[rv]):
        assert arm.within_limits(q)
        p = arm.fk(q)
        assert np.all(np.abs(p - m.grid.centres(np.array([v]))[0]) <= m.grid.voxel / 2 + 1e-9)
    assert np.isnan(m.q[~m.reachable]).all()
    assert np.allclose(m.manipulability[rv], manipulability_pinocchio(arm, m.q[rv]))
    assert m.dropped == 0 and m.verified == len(rv)


def test_orientations_found_are_real(coarse):
    """Every pair marked found has a q that Pinocchio puts within h/2 of the voxel's centre
    at the orientation's rotation error below rot_tol; the fraction is found pairs over K."""
    import pinocchio as pin
    m, _ = coarse
    arm = models.load_arm("panda")
    R = uniform_rotations(COARSE.orientations, COARSE.seed)
    v, k = np.nonzero(m.orient_ok)
    assert len(v) > 100
    for vi, ki in zip(v, k):
        q = m.orient_q[vi, ki]
        assert arm.within_limits(q)
        T = arm.placement(q)
        assert np.linalg.norm(T.translation - m.grid.centres(np.array([vi]))[0]) < COARSE.voxel / 2
        assert np.linalg.norm(pin.log3(R[ki] @ T.rotation.T)) < COARSE.rot_tol
    assert np.isnan(m.orient_q[~m.orient_ok]).all()
    assert np.allclose(m.fraction, m.orient_ok.sum(axis=1) / COARSE.orientations)
    assert not m.orient_ok[~m.reachable].any()
    assert m.pairs_refuted == 0 and m.pairs_checked == min(len(v), 5000)


def test_outputs_and_render(coarse, tmp_path):
    m, _ = coarse
    written = output.write(m, tmp_path, (10, 10), 1000)
    assert {p.name for p in written} >= {"grid.csv", "counts.csv", "slices.png", "view3d.png"}
    grid = pd.read_csv(tmp_path / "grid.csv")
    assert len(grid) == m.grid.size
    q = grid[[f"q{c}" for c in range(7)]].to_numpy()
    assert np.array_equal(q, m.q, equal_nan=True)   # 17 digits: the q read back is the q stored
    text = render(tmp_path)
    assert "Recall" in text and "**met**" in text and "reach/slices.png" in text
    assert render(tmp_path / "absent") is None


def _cli(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "study.reach", "--arm", "panda", "--voxel", "0.2",
            "--orientations", "12", "--samples", "4000", "--check-samples", "0", "--jobs", "1",
            "--chunk", "4", "--quiet", "--no-figures", "--out", str(out), *extra]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}


def test_resume_after_kill_gives_the_same_map(tmp_path):
    ref = build(ReachConfig(arm="panda", voxel=0.2, orientations=12, samples=4000, check_samples=0,
                            chunk=4), tmp_path / "ref", jobs=1, progress=False)
    out = tmp_path / "killed"
    proc = subprocess.Popen(_cli(out), env=_env(), cwd=ROOT)
    work = out / WORK_FOLDER
    t0 = time.monotonic()
    try:
        while time.monotonic() - t0 < 120:   # kill once a few orientation chunks are saved
            if len(list(work.glob("orient-*.npz"))) >= 3 or proc.poll() is not None:
                break
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
    finally:
        rc = proc.wait()
    assert rc == -signal.SIGKILL, "the run ended before it could be killed"
    assert not (out / "grid.csv").exists() and (work / "position.npz").is_file()
    done = subprocess.run(_cli(out), env=_env(), cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    got = pd.read_csv(out / "grid.csv")
    want = output.grid_frame(ref)
    assert list(got.columns) == list(want.columns)
    for col in want.columns:
        if col == "manipulability":   # det(J J^T) goes through BLAS / LAPACK: equal to rounding
            assert np.allclose(got[col], want[col], rtol=1e-12, atol=0, equal_nan=True)
        elif want[col].dtype.kind == "f":
            assert np.array_equal(got[col].to_numpy(), want[col].to_numpy(), equal_nan=True), col
        else:
            assert got[col].fillna("").astype(str).tolist() == want[col].astype(str).tolist(), col
    assert not work.exists()


@pytest.mark.parametrize("args, words", [
    (["--voxel", "0"], "voxel"),
    (["--voxel", "-0.1"], "voxel"),
    (["--voxel", "1e-4"], "larger voxel"),
    (["--arm", "nope"], "arm 'nope'"),
    (["--orientations", "0"], "orientations"),
    (["--samples", "-1"], "samples"),
    (["--rot-tol", "0"], "rot_tol"),
])
def test_bad_arguments_are_named(tmp_path, args, words):
    from study.reach.cli import main
    assert main(["--out", str(tmp_path / "o"), "--quiet", *args]) == 2
    assert not (tmp_path / "o" / "grid.csv").exists()
    with pytest.raises(ReachError, match=words.replace("(", r"\(")):
        cfg = ReachConfig(**_as_config(args))
        build(cfg, tmp_path / "p", jobs=1, progress=False)


def _as_config(args: list[str]) -> dict:
    key = args[0].lstrip("-").replace("-", "_")
    value: object = args[1]
    if key in ("voxel", "rot_tol"):
        value = float(args[1])
    elif key in ("orientations", "samples"):
        value = int(args[1])
    return {key: value}


def test_jobs_argument_and_other_settings_refused(tmp_path, capsys):
    from study.reach.cli import main
    with pytest.raises(SystemExit):
        main(["--jobs", "zero", "--out", str(tmp_path)])
    assert "--jobs" in capsys.readouterr().err
    cfg = ReachConfig(arm="panda", voxel=0.3, orientations=2, samples=500, check_samples=0)
    build(cfg, tmp_path, jobs=1, progress=False, keep=True)
    with pytest.raises(ReachError, match="other settings.*orientations"):
        build(ReachConfig(arm="panda", voxel=0.3, orientations=3, samples=500), tmp_path, jobs=1,
              progress=False)


def test_the_map_batch_rows_are_methods_solve_rows():
    """The map's batch solve is methods.solve_many: row i equals methods.solve with the row
    seed (no rotation error for position)."""
    import methods

    arm = models.load_arm("panda")
    targets = np.array([[0.4, 0.1, 0.5], [0.3, -0.2, 0.6], [0.1, 0.5, 0.3]])
    res = methods.solve_many(arm, targets, tol=0.01, restarts=3, seed=5, threads=1)
    assert res.rotation_error is None
    for i, t in enumerate(targets):
        one = methods.solve(arm, t, tol=0.01, restarts=3, seed=methods.row_seed(5, i))
        assert np.array_equal(res.q[i], one.q) and res.converged[i] == one.converged
        assert abs(res.position_error[i] - one.error) < 1e-12   # the same q; FK by another route
