"""The forward kinematics compiled for one chain (methods.kernel.specialize) against the
kernel's generic one, bit for bit, and the batch that runs on it against methods.solve."""

from __future__ import annotations

import numpy as np
import pytest

import methods
import models
from methods import batch
from methods.kernel import cache as kernel_cache
from models.catalog import CATALOG

pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)

#: a chain with every branch of the generic forward kinematics: placements that are the
#: identity, a signed permutation and a general rotation; revolute axes along x, y, z (and
#: -z), off-axis; a prismatic joint on an off-axis direction
MIXED_URDF = """<robot name="mixed">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/>
  <link name="l5"/><link name="l6"/><link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.3" rpy="1.5707963267948966 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0.2 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j3" type="prismatic"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.2 0 0.1" rpy="0.1 0.2 0.3"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-0.4" upper="0.4" effort="1" velocity="1"/></joint>
  <joint name="j4" type="revolute"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0.1 0.2" rpy="0 0 3.141592653589793"/><axis xyz="0.48 0.6 0.64"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j5" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0.3 0 0" rpy="0 -1.5707963267948966 0"/><axis xyz="0 0 -1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j6" type="revolute"><parent link="l5"/><child link="l6"/>
    <origin xyz="0 0 0.1" rpy="0.4 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="tip_joint" type="fixed"><parent link="l6"/><child link="tip"/>
    <origin xyz="0.05 0.02 0.1" rpy="0.2 0.1 0"/></joint>
</robot>"""


@pytest.fixture(scope="module")
def harness():
    """An njit loop over configurations calling the generic forward kinematics (fk = 0) or
    the specialized one (its address), returning every output."""
    from numba import njit

    jit = kernel_cache.load()
    forward, call_fk = jit.forward, jit._call_fk

    @njit
    def outputs(Q, k, fk, rot, jf, ji, endT):
        N = Q.shape[0]
        org, zax = np.zeros((N, k, 3)), np.zeros((N, k, 3))
        R, p = np.zeros((N, 3, 3)), np.zeros((N, 3))
        for i in range(N):
            if fk != 0:
                call_fk(fk, Q[i], org[i], zax[i], R[i], p[i], rot)
            else:
                forward(Q[i], org[i], zax[i], R[i], p[i], jf, ji, endT, rot)
        return org, zax, R, p

    return outputs


def _arm(name, tmp_path_factory):
    if name == "mixed":
        path = tmp_path_factory.mktemp("mixed") / "mixed.urdf"
        path.write_text(MIXED_URDF)
        return models.load_arm(path, end_frame="tip")
    return models.load_arm(name)


def _address(arm):
    from methods.kernel import specialize
    from methods.kernel.methods import kernel_for

    k = kernel_for(arm)
    jf, ji, endT = k.arrays
    return specialize.address(jf, ji, endT, k.n, arm.name), k


@pytest.mark.parametrize("name", sorted(CATALOG) + ["mixed"])
def test_specialized_forward_kinematics_equals_the_generic_one_bit_for_bit(harness, name,
                                                                          tmp_path_factory):
    arm = _arm(name, tmp_path_factory)
    fk, k = _address(arm)
    assert fk != 0
    jf, ji, endT = k.arrays
    rng = np.random.default_rng(11)
    Q = rng.uniform(arm.lower, arm.upper, size=(500, arm.dof))
    Q[:50] *= 3.0   # beyond the limits too: angles in other quadrants of sincos
    for rot in (True, False):
        ours = harness(Q, k.k, fk, rot, jf, ji, endT)
        generic = harness(Q, k.k, 0, rot, jf, ji, endT)
        for a, b in zip(ours, generic):
            assert a.tobytes() == b.tobytes()
    # and against Pinocchio (an independent FK), so that both are not wrong alike
    org, zax, R, p = harness(Q[50:80], k.k, fk, True, jf, ji, endT)
    for i, q in enumerate(Q[50:80]):
        T = arm.placement(q)
        np.testing.assert_allclose(p[i], T.translation, rtol=0, atol=1e-12)
        np.testing.assert_allclose(R[i], T.rotation, rtol=0, atol=1e-12)


def test_the_mixed_chain_takes_every_branch(tmp_path_factory):
    from methods.kernel.methods import kernel_for

    arm = _arm("mixed", tmp_path_factory)
    jf, ji, _ = kernel_for(arm).arrays
    assert set(ji[:, 3].tolist()) == {0, 1, 2}   # placement kinds: general, identity, permutation
    assert set(ji[:, 0].tolist()) == {0, 1}      # revolute and prismatic
    axes = {tuple(np.flatnonzero(a).tolist()) for a in jf[:, 12:15]}
    assert {(0,), (1,), (2,), (0, 1, 2)} <= axes


@pytest.mark.parametrize("pose", [False, True])
@pytest.mark.parametrize("threads", [1, 2])
def test_a_batch_on_the_specialized_kinematics_equals_solve_and_the_generic_batch(monkeypatch, pose,
                                                                                  threads):
    arm = models.load_arm("panda")
    rng = np.random.default_rng(5)
    N = 40
    Ts = [arm.placement(rng.uniform(arm.lower, arm.upper)) for _ in range(N)]
    P = np.array([T.translation for T in Ts])
    R = np.array([T.rotation for T in Ts]) if pose else None
    monkeypatch.setattr(batch, "SPECIALIZED_ROWS", 1)
    ours = methods.solve_many(arm, P, rotations=R, seed=3, threads=threads)
    monkeypatch.setattr(batch, "SPECIALIZED_ROWS", 10**9)
    generic = methods.solve_many(arm, P, rotations=R, seed=3, threads=threads)
    assert ours.q.tobytes() == generic.q.tobytes()
    assert np.array_equal(ours.observations, generic.observations)
    assert np.array_equal(ours.status, generic.status)
    seeds = batch.row_seeds(3, N)
    for i in range(0, N, 7):
        one = methods.solve(arm, P[i], rotation=None if R is None else R[i], seed=int(seeds[i]))
        assert one.q.tobytes() == ours.q[i].tobytes()
        assert one.status.value == ours.status[i]


def test_only_a_batch_of_specialized_rows_or_more_waits_for_the_compile(monkeypatch):
    calls = []
    from methods.kernel import specialize

    monkeypatch.setattr(specialize, "address", lambda *a, **k: calls.append(a) or 0)
    chain = (np.zeros((1, 17)), np.zeros((1, 7), np.int64), np.zeros(12), 1)
    assert batch._fk_address(chain, batch.SPECIALIZED_ROWS - 1, "x") == 0
    assert calls == []
    batch._fk_address(chain, batch.SPECIALIZED_ROWS, "x")
    assert len(calls) == 1


def test_a_failed_compile_is_said_and_the_generic_kinematics_used(monkeypatch, capsys):
    from methods.kernel import specialize

    def fail(text, name, uncached):
        raise RuntimeError("no compiler today")

    monkeypatch.setattr(specialize, "_compile", fail)
    monkeypatch.setattr(specialize, "_COMPILED", {})
    monkeypatch.setattr(specialize, "_ADDRESSES", {})
    jf = np.zeros((1, 17))
    jf[0, 14] = jf[0, 15] = 1.0   # one revolute joint about z
    ji = np.array([[0, 0, 1, 1, 0, 1, 2]], np.int64)
    assert specialize.address(jf, ji, np.r_[np.eye(3).ravel(), 0.0, 0.0, 0.1], 1, "a test chain") == 0
    err = capsys.readouterr().err
    assert "a test chain" in err and "no compiler today" in err and "the generic one is used" in err


def test_without_a_writable_directory_it_compiles_uncached(monkeypatch, tmp_path):
    from methods.kernel import specialize

    monkeypatch.setattr(specialize, "_folder", lambda: None)
    monkeypatch.setattr(specialize, "_COMPILED", {})
    monkeypatch.setattr(specialize, "_ADDRESSES", {})
    jf = np.zeros((1, 17))
    jf[0, 14] = jf[0, 15] = 1.0
    jf[0, 9] = 0.25   # a novel chain: nothing of it cached
    ji = np.array([[0, 0, 1, 1, 0, 1, 2]], np.int64)
    endT = np.r_[np.eye(3).ravel(), 0.5, 0.0, 0.0]
    fk = specialize.address(jf, ji, endT, 1)
    assert fk != 0
    org, zax, R, p = np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((3, 3)), np.zeros(3)
    jit = kernel_cache.load()
    from numba import njit

    @njit
    def call(fk, q, org, zax, R, p):
        jit._call_fk(fk, q, org, zax, R, p, True)

    call(fk, np.array([0.3]), org, zax, R, p)
    np.testing.assert_allclose(p, [0.25 + 0.5 * np.cos(0.3), 0.5 * np.sin(0.3), 0.0], atol=1e-15)


def test_a_generated_module_is_written_once(monkeypatch, tmp_path):
    from methods.kernel import specialize

    path = tmp_path / "fk_x.py"
    specialize._write_once(path, "x = 1\n")
    stamp = path.stat().st_mtime_ns
    specialize._write_once(path, "x = 1\n")
    assert path.stat().st_mtime_ns == stamp
    specialize._write_once(path, "x = 2\n")   # a different text (never, by its name) is replaced
    assert path.read_text() == "x = 2\n"
