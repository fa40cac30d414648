"""methods.solve: target forms, both tasks, rotation handling, restarts, bad inputs, fallback."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import methods
import models
from methods.kernel import starts

ROOT = Path(__file__).resolve().parents[1]
#: within panda's reach bound (0.986 m about its first joint, at z = 0.333) but beyond what its
#: links reach: a target every method fails on without being refused as out of reach
UNREACHABLE = [0.95, 0.0, 0.333]


@pytest.fixture(scope="module")
def panda():
    return models.load_arm("panda")


@pytest.fixture(scope="module")
def goal(panda):
    return panda.placement(panda.random_configuration(np.random.default_rng(21)))


def independent_errors(name, q, T):
    arm = models.load_arm(name)   # a fresh load: not the arm solve used
    M = arm.placement(q)
    return (np.linalg.norm(M.translation - T.translation),
            np.linalg.norm(pin.log3(T.rotation @ M.rotation.T)), arm.within_limits(q, 1e-9))


@pytest.mark.parametrize("form", ["list", "array", "matrix", "se3", "rotation"])
def test_every_target_form(goal, form):
    target = {"list": goal.translation.tolist(), "array": goal.translation, "matrix": goal.homogeneous,
              "se3": goal, "rotation": goal.translation}[form]
    rotation = goal.rotation if form == "rotation" else None
    res = methods.solve("panda", target, rotation=rotation)
    assert res.converged, res.message
    pos, rot, within = independent_errors("panda", res.q, goal)
    assert pos < 1e-4 and within and np.isclose(res.error, pos)
    if form in ("matrix", "se3", "rotation"):   # a rotation makes the task pose: it is met
        assert rot < 1e-3
    else:
        assert rot > 1e-3   # a position target leaves the orientation free (here: elsewhere)


@pytest.mark.parametrize("name", ["paper", "panda", "xarm7", "ur5", "kinova"])
def test_both_tasks_on_every_catalog_arm(name):
    arm = models.load_arm(name)
    rng = np.random.default_rng(5)
    poses = 0
    for i in range(6):
        T = arm.placement(arm.random_configuration(rng))
        res = methods.solve(arm, T.translation, seed=i)
        assert res.converged and independent_errors(name, res.q, T)[0] < 1e-4
        if name != "paper":   # 4 joints cannot meet a pose
            res = methods.solve(arm, T, seed=i)
            pos, rot, within = independent_errors(name, res.q, T)
            assert res.converged == (pos < 1e-4 and rot < 1e-3 and within)
            poses += res.converged
    assert name == "paper" or poses >= 5   # pose targets: ~98 % within 20 restarts


@pytest.mark.parametrize("method", ["kernel-newton", "lm:w=0.1", "newton-const:h=1", "dls:damping=0.01",
                                    "rtb-lm"])
def test_other_methods_restart_inside_too(goal, method):
    if method.split(":")[0] not in methods.available():
        pytest.skip(f"{method} unavailable here")
    res = methods.solve("panda", goal, method=method)
    assert res.converged and independent_errors("panda", res.q, goal)[1] < 1e-3
    far = methods.solve("panda", UNREACHABLE, method=method, restarts=3, max_iter=10)
    assert not far.converged and far.counts.restarts == 3 and np.isfinite(far.error)


def test_python_methods_get_the_kernels_starts(panda):
    lo, hi = starts.draw_box(panda.lower, panda.upper)
    res = methods.solve(panda, UNREACHABLE, method="newton-const:h=1", restarts=2, max_iter=3, seed=4)
    np.testing.assert_array_equal(res.trace_q[0], starts.start(4, 2, lo, hi))
    ker = methods.solve(panda, UNREACHABLE, method="kernel-newton", restarts=2, max_iter=3, seed=4)
    np.testing.assert_array_equal(ker.trace_q[0], res.trace_q[0])


def test_same_seed_same_answer_and_q0_is_the_first_start(panda, goal):
    a = methods.solve(panda, goal, seed=3)
    b = methods.solve(panda, goal, seed=3)
    np.testing.assert_array_equal(a.q, b.q)
    q0 = panda.random_configuration(np.random.default_rng(0))
    c = methods.solve(panda, goal.translation, q0=q0, restarts=0, max_iter=1)
    np.testing.assert_array_equal(c.trace_q[0], q0)


def test_limits_off_lets_q_leave_them():
    arm = models.load_arm("paper")
    target = arm.fk(arm.upper + 0.3)   # reachable only outside the box (or by symmetry)
    res = methods.solve(arm, target, limits=False)
    assert res.converged


def test_converged_is_checked_not_taken_from_the_method(panda, goal, monkeypatch):
    from methods.kernel import methods as km

    real = km.ArmKernel.call

    def lying(self, *args, **kwargs):   # claims convergence at its start
        code, out, trace = real(self, *args, **kwargs)
        out[:self.n] = trace[0, :self.n]
        return 0, out, trace

    monkeypatch.setattr(km.ArmKernel, "call", lying)
    _solve_mod()._FAST.clear()   # the full path (the fast path has its own check, tested below)
    _solve_mod()._LAST.clear()
    res = methods.solve(panda, goal)
    assert res.status is methods.Status.MAX_ITER and "refutes" in res.message


@pytest.mark.parametrize("kwargs,match", [
    (dict(arm="nope", target=[0.3, 0.0, 0.5]), "catalog"),
    (dict(arm=3, target=[0.3, 0.0, 0.5]), "arm must be"),
    (dict(target=[0.3, 0.0]), "shape"),
    (dict(target="abc"), "3-vector"),
    (dict(target=[0.3, np.nan, 0.5]), "non-finite"),
    (dict(target=np.eye(4) * 2), "homogeneous"),
    (dict(target=np.diag([1.0, 1.0, 2.0, 1.0])), "not a rotation"),
    (dict(target=[0.3, 0.0, 0.5], rotation=np.diag([1.0, -1.0, 1.0])), "not a rotation"),
    (dict(target=[0.3, 0.0, 0.5], rotation=np.eye(2)), "3 x 3"),
    (dict(target=pin.SE3.Identity(), rotation=pin.exp3(np.array([0.0, 0.0, 1.0]))), "twice"),
    (dict(target=[0.3, 0.0, 0.5], q0=np.zeros(3)), "q0 must be 7"),
    (dict(target=[0.3, 0.0, 0.5], q0=np.full(7, 5.0)), "outside the joint limits"),
    (dict(target=[0.3, 0.0, 0.5], tol=0.0), "tol"),
    (dict(target=[0.3, 0.0, 0.5], rot_tol=-1.0), "rot_tol"),
    (dict(target=[0.3, 0.0, 0.5], restarts=-1), "restarts"),
    (dict(target=[0.3, 0.0, 0.5], max_iter=0), "max_iter"),
    (dict(target=[0.3, 0.0, 0.5], seed=-2), "seed"),
    (dict(target=[0.3, 0.0, 0.5], seed=2 ** 63), "seed"),
    (dict(target=[0.3, 0.0, 0.5], limits="yes"), "limits"),
    (dict(target=[0.3, 0.0, 0.5], method="lm:w"), "param=value"),
])
def test_bad_inputs_raise_invalid_problem(kwargs, match):
    kwargs = {"arm": "panda", **kwargs}
    arm, target = kwargs.pop("arm"), kwargs.pop("target")
    with pytest.raises(methods.InvalidProblem, match=match):
        methods.solve(arm, target, **kwargs)


def test_same_rotation_given_twice_is_fine(goal):
    assert methods.solve("panda", goal, rotation=goal.rotation).converged


def test_unknown_method_and_unsupported_task():
    with pytest.raises(methods.UnknownMethod, match="kernel-lm"):
        methods.solve("panda", [0.3, 0.0, 0.5], method="newton-magic")
    with pytest.raises(methods.UnsupportedTask, match="pose"):
        methods.solve("panda", pin.SE3.Identity(), method="newton-adaptive")


def test_without_numba_the_kernel_is_listed_unavailable_and_solve_falls_back():
    """The no-numba path, in a fresh process (the kernel methods register at import)."""
    code = """
import json, warnings, numpy as np, methods
out = {"available": methods.available(), "unavailable": methods.unavailable()}
with warnings.catch_warnings(record=True) as w:
    warnings.simplefilter("always")
    res = methods.solve("panda", [0.4, 0.2, 0.5])
    res2 = methods.solve("panda", [0.4, 0.2, 0.5], method="kernel-newton")
out.update(method=res.method, method2=res2.method, converged=bool(res.converged),
           warnings=[str(x.message) for x in w])
try:
    methods.get("kernel-lm")
except methods.MethodUnavailable as exc:
    out["get"] = str(exc)
print(json.dumps(out))
"""
    env = {**os.environ, methods.kernel.NO_NUMBA_ENV: "1", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert "kernel-lm" not in out["available"] and "kernel-newton" not in out["available"]
    assert methods.kernel.NO_NUMBA_ENV in out["unavailable"]["kernel-lm"]
    assert out["method"] == "lm" and out["method2"] == "newton-const" and out["converged"]
    assert any("unavailable" in w and "'lm'" in w for w in out["warnings"])
    assert "unavailable" in out["get"]


def _solve_mod():
    return sys.modules["methods.solve"]


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
@pytest.mark.parametrize("pose", [False, True])
def test_fast_path_equals_the_full_path(panda, pose):
    """The second call with the same settings takes the fast path: same q, status, counts,
    trace and message as the full path (Pinocchio's check), and converged is true exactly when
    an independent check of the returned q passes."""
    from methods.kernel.methods import KernelResult

    sm = _solve_mod()
    rng = np.random.default_rng(31)
    kinds = set()
    for i in range(25):
        T = panda.placement(panda.random_configuration(rng))
        p = T.translation.copy() if i % 5 else np.array(UNREACHABLE)   # some unreachable
        rot = T.rotation.copy() if pose else None
        q0 = panda.random_configuration(rng) if i % 2 else None
        sm._FAST.clear()
        sm._LAST.clear()
        full = methods.solve(panda, p, rotation=rot, q0=q0, seed=i, restarts=3)
        fast = methods.solve(panda, p, rotation=rot, q0=q0, seed=i, restarts=3)
        assert not isinstance(full, KernelResult) and isinstance(fast, KernelResult)
        np.testing.assert_array_equal(fast.q, full.q)
        assert fast.status == full.status and fast.counts == full.counts and fast.message == full.message
        np.testing.assert_array_equal(fast.trace_q, full.trace_q)
        np.testing.assert_array_equal(fast.trace_renewed, full.trace_renewed)
        np.testing.assert_array_equal(fast.trace_h, full.trace_h)
        np.testing.assert_array_equal(fast.r, full.r)
        assert np.isclose(fast.error, full.error, rtol=0, atol=1e-12)
        M = models.load_arm("panda").placement(fast.q)
        ok = (np.linalg.norm(M.translation - p) < 1e-4 and panda.within_limits(fast.q, 1e-9)
              and (not pose or np.linalg.norm(pin.log3(T.rotation @ M.rotation.T)) < 1e-3))
        assert fast.converged == ok
        kinds.add(ok)
    assert kinds == {True, False}


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
def test_fast_path_result_is_an_ordinary_result(panda, goal):
    import dataclasses

    methods.solve(panda, goal.translation.copy())
    res = methods.solve(panda, goal.translation.copy())
    assert type(res).__name__ == "KernelResult" and res.converged
    assert res.method == "kernel-lm" and res.system == "known" and res.params["clamp"] is True
    assert res.counts.joint_updates >= len(res.trace_q) - 1   # the trace: the last attempt's
    assert res.counts.observations == res.counts.restarts + 1 + res.counts.joint_updates
    assert res.row()["status"] == "converged" and res.wall_time_s > 0
    copy = dataclasses.replace(res, message="edited")
    assert copy.message == "edited" and np.array_equal(copy.q, res.q) and copy.counts == res.counts
    res.status = methods.Status.MAX_ITER   # fields stay assignable
    assert not res.converged
    assert len(res.trace_secant) == len(res.trace_q) and not res.trace_secant.any()


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
@pytest.mark.parametrize("kwargs,match", [
    (dict(target=np.array([0.3, np.nan, 0.5])), "non-finite"),
    (dict(target=np.array([0.3, 0.0])), "shape"),
    (dict(target=np.array([0.3, 0.0, 0.5]), q0=np.full(7, 5.0)), "outside the joint limits"),
    (dict(target=np.array([0.3, 0.0, 0.5]), q0=np.zeros(3)), "q0 must be 7"),
    (dict(target=np.array([0.3, 0.0, 0.5]), q0=np.full(7, np.nan)), "non-finite"),
    (dict(target=np.array([0.3, 0.0, 0.5]), rotation=np.diag([1.0, -1.0, 1.0])), "not a rotation"),
    (dict(target=np.array([0.3, 0.0, 0.5]), rotation=np.eye(3) * 2), "not a rotation"),
])
def test_fast_path_still_names_bad_inputs(panda, kwargs, match):
    """After a call that built the fast path, bad array inputs still raise the full path's errors."""
    rotation = kwargs.get("rotation")
    methods.solve(panda, np.array([0.3, 0.0, 0.5]), rotation=None if rotation is None else np.eye(3))
    with pytest.raises(methods.InvalidProblem, match=match):
        methods.solve(panda, **kwargs)


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
def test_fast_path_takes_other_array_types_through_the_full_path(panda, goal):
    """int, read-only or strided arrays: numba is compiled for one signature; they go the full
    path and give the same answer."""
    p = goal.translation.copy()
    q0 = panda.random_configuration(np.random.default_rng(4))
    ref = methods.solve(panda, p, q0=q0)
    ro = q0.copy()
    ro.flags.writeable = False
    strided = np.repeat(q0, 2)[::2]
    for q in (ro, strided):
        np.testing.assert_array_equal(methods.solve(panda, p, q0=q).q, ref.q)
    assert methods.solve(panda, np.array([0, 0, 1]), restarts=1).counts.restarts <= 1


def _odd_forms(v):
    """The same numbers as arrays the compiled entry must not be handed as they are."""
    ro = v.copy()
    ro.flags.writeable = False
    return {"read-only": ro, "strided": np.repeat(v, 2)[::2], "big-endian": v.astype(">f8"),
            "float32": v.astype(np.float32), "column": v.reshape(-1, 1)[:, 0],
            "fortran 2-d view": np.asfortranarray(np.stack([v, v]))[0]}


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
@pytest.mark.parametrize("pose", [False, True])
def test_fast_path_hands_the_compiled_entry_only_its_own_types(panda, goal, pose):
    """The fast path calls the compiled entry point without numba's type dispatch, so it
    checks dtype, dimension and contiguity itself: every other form of the same numbers (for
    q0 and for the target) gives the answer of a float64 copy through the full path, exactly
    (the entry point would read a big-endian or float32 array as garbage)."""
    R = goal.rotation if pose else None
    p = goal.translation.copy()
    q0 = panda.random_configuration(np.random.default_rng(5))
    methods.solve(panda, p, rotation=R, q0=q0)   # builds the fast path
    ref = methods.solve(panda, p, rotation=R, q0=q0)
    assert type(ref).__name__ == "KernelResult"   # the fast path itself
    for name, q in _odd_forms(q0).items():
        got = methods.solve(panda, p, rotation=R, q0=q)
        # float32 rounds the numbers: then the answer for the rounded start
        want = ref if name != "float32" else methods.solve(panda, p, rotation=R, q0=q.astype(float))
        np.testing.assert_array_equal(got.q, want.q, err_msg=f"q0 {name}")
        assert got.status == want.status
    for name, t in _odd_forms(p).items():
        got = methods.solve(panda, t, rotation=R, q0=q0)
        want = ref if name != "float32" else methods.solve(panda, t.astype(float), rotation=R, q0=q0)
        np.testing.assert_array_equal(got.q, want.q, err_msg=f"target {name}")


def test_take_buffer_hands_out_only_buffers_nothing_holds():
    """By reference count: a buffer of the pool is handed out when nothing but the pool holds
    it (the test keeps ids, not names, of the pool's buffers)."""
    from methods.kernel.methods import new_pool, take_buffer

    pool = new_pool(5)
    first, second = id(pool[0]), id(pool[1])
    assert id(take_buffer(pool, 5)) == first      # nothing holds either: the first slot
    held = take_buffer(pool, 5)
    assert id(held) == first
    assert id(take_buffer(pool, 5)) == second     # `held` holds the first
    view = pool[1][1:3]                           # a view holds its base too
    new = take_buffer(pool, 5)
    assert id(new) not in (first, second) and new.shape == (5,)
    assert pool[0] is new and id(pool[1]) == second   # the old first stays with `held`
    assert id(take_buffer(pool, 5)) != id(new)    # `new` is held by this test's name
    del new, view
    assert id(take_buffer(pool, 5)) == id(pool[0])


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
@pytest.mark.parametrize("pose", [False, True])
def test_fast_path_never_overwrites_a_result_someone_holds(panda, goal, pose):
    """Fast-path results share a pool of output buffers; whatever is still held (a result, or
    only its q) keeps its numbers, equal to those of the same solve on the full path."""
    R = goal.rotation if pose else None
    rng = np.random.default_rng(9)
    targets = [panda.placement(panda.random_configuration(rng)).translation for _ in range(6)]
    full = [methods.solve(panda, t.tolist(), rotation=R, seed=k) for k, t in enumerate(targets)]
    methods.solve(panda, targets[0], rotation=R)   # builds the fast path
    held, qs = [], []
    for k, t in enumerate(targets):
        res = methods.solve(panda, t, rotation=R, seed=k)
        assert type(res).__name__ == "KernelResult"
        if k % 3 == 0:
            held.append(res)                 # the whole result
        elif k % 3 == 1:
            qs.append((k, res.q))            # its q only (a view of the buffer)
        # k % 3 == 2: dropped at the next call
    for res, k in zip(held, range(0, 6, 3)):
        np.testing.assert_array_equal(res.q, full[k].q)
        assert res.status == full[k].status and res.counts == full[k].counts
        np.testing.assert_array_equal(res.trace_q, full[k].trace_q)
    for k, q in qs:
        np.testing.assert_array_equal(q, full[k].q)


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
@pytest.mark.parametrize("form", ["array", "list", "matrix"])
def test_kept_results_keep_their_numbers_in_a_compact_copy(panda, goal, form):
    """A caller that keeps every result: once both pooled buffers are held, each result gets
    a copy of what it reads (out and its trace rows), no larger than that, with the numbers of
    the same solve on the full path (a fresh Arm object: its fast path starts cold)."""
    from methods.kernel.methods import OUT

    rng = np.random.default_rng(21)
    qs = [panda.random_configuration(rng) for _ in range(8)]
    Ts = [panda.placement(q) for q in qs]

    def given(T):
        if form == "matrix":
            return T.homogeneous.copy()
        return T.translation.tolist() if form == "list" else T.translation.copy()

    full = [methods.solve(panda, given(T), seed=k) for k, T in enumerate(Ts)]
    arm = models.load_arm("panda")
    methods.solve(arm, given(Ts[0]))   # builds this arm's fast path
    kept = [methods.solve(arm, given(T), seed=k) for k, T in enumerate(Ts)]
    n = panda.dof
    for k, (res, ref) in enumerate(zip(kept, full)):
        assert type(res).__name__ == "KernelResult"
        np.testing.assert_array_equal(res.q, ref.q)
        assert res.status == ref.status and res.counts == ref.counts and res.message == ref.message
        np.testing.assert_array_equal(res.trace_q, ref.trace_q)
        np.testing.assert_array_equal(res.trace_r, ref.trace_r)
        buf = res._f[1]
        if k >= 2:   # past the two pooled buffers: the copy holds out and the trace rows only
            assert buf.size == n + OUT + len(ref.trace_q) * (n + 5)
            back = pickle.loads(pickle.dumps(res))   # and pickles as any result
            np.testing.assert_array_equal(back.trace_r, ref.trace_r)
            assert back.counts == ref.counts and back.error == res.error


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
def test_two_arm_objects_alternating_both_take_the_fast_path(goal):
    a, b = models.load_arm("panda"), models.load_arm("panda")
    p = goal.translation.copy()
    methods.solve(a, p)
    methods.solve(b, p)
    for _ in range(3):
        ra, rb = methods.solve(a, p), methods.solve(b, p)
        assert type(ra).__name__ == type(rb).__name__ == "KernelResult"
        np.testing.assert_array_equal(ra.q, rb.q)
