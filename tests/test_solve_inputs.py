"""methods.solve: every input form on the fast path, bad inputs refused the same cold and warm,
results that pickle and copy, the rotation error, method specs, bounded caches."""

from __future__ import annotations

import copy
import gc
import pickle
import sys
import weakref

import numpy as np
import pinocchio as pin
import pytest

import methods
import models

needs_kernel = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)


def _sm():
    return sys.modules["methods.solve"]


def _cold():
    """Forget every fast path: the next call takes the full path."""
    _sm()._FAST.clear()
    _sm()._LAST.clear()


@pytest.fixture(scope="module")
def panda():
    return models.load_arm("panda")


@pytest.fixture(scope="module")
def goal(panda):
    return panda.placement(panda.random_configuration(np.random.default_rng(5)))


def _forms(T: pin.SE3) -> dict[str, tuple[tuple, dict]]:
    """Every documented target form of ``T``; the spatialmath ones only where spatialmath is
    installed (it comes with the peers extra, not with the test extra)."""
    p, R, H = T.translation.copy(), T.rotation.copy(), T.homogeneous.copy()
    forms = {
        "array": ((p,), {}), "list": ((p.tolist(),), {}), "tuple": ((tuple(p.tolist()),), {}),
        "list+rotation": ((p.tolist(),), {"rotation": R}), "rotation": ((p,), {"rotation": R}),
        "matrix": ((H,), {}), "pin.SE3": ((pin.SE3(R, p),), {}),
        "matrix+same rotation": ((H,), {"rotation": R}),
        "rotation=pin.SE3": ((p,), {"rotation": pin.SE3(R, p)}),
    }
    try:
        import spatialmath
    except ImportError:
        return forms
    forms["spatialmath.SE3"] = ((spatialmath.SE3(H, check=False),), {})
    forms["rotation=SO3"] = ((p,), {"rotation": spatialmath.SO3(R, check=False)})
    return forms


#: forms that always take the full path (a rotation given twice is compared there; rotation
#: objects are read there)
FULL_PATH = ("matrix+same rotation", "rotation=SO3", "rotation=pin.SE3")


@needs_kernel
@pytest.mark.parametrize("form", list(_forms(pin.SE3.Identity())))
def test_every_form_reaches_the_fast_path_with_the_arrays_answer(panda, goal, form):
    """Cold (full path, Pinocchio's check) and warm (fast path) give the answer of the plain
    array form, and the warm call is the fast path's lazily built result."""
    from methods.kernel.methods import KernelResult

    args, kwargs = _forms(goal)[form]
    pose = form not in ("array", "list", "tuple")
    ref_kw = {"rotation": goal.rotation.copy()} if pose else {}
    _cold()
    ref = methods.solve(panda, goal.translation.copy(), seed=3, **ref_kw)
    _cold()
    cold = methods.solve(panda, *args, seed=3, **kwargs)
    warm = methods.solve(panda, *args, seed=3, **kwargs)
    assert not isinstance(cold, KernelResult)
    if form not in FULL_PATH:
        assert isinstance(warm, KernelResult)
    for res in (cold, warm):
        np.testing.assert_array_equal(res.q, ref.q)
        assert res.status == ref.status and res.counts == ref.counts and res.converged
    M = models.load_arm("panda").placement(warm.q)   # an independent arm object
    assert np.linalg.norm(M.translation - goal.translation) < 1e-4
    if pose:
        assert np.linalg.norm(pin.log3(goal.rotation @ M.rotation.T)) < 1e-3


P = [0.4, 0.2, 0.5]
R = pin.exp3(np.array([0.3, -0.2, 0.1]))
_PANDA = models.load_arm("panda")
Q0 = 0.5 * (_PANDA.lower + _PANDA.upper)   # a start within the limits


def _bad_cases():
    """(name, kwargs of the bad call, kwargs of a good call with the same settings, error, match)"""
    t = np.array(P)
    rot = {"rotation": R}
    IP, OR = methods.InvalidProblem, methods.errors.OutOfReach
    return [
        ("complex target", dict(target=t + 1j), dict(target=t), IP, "complex"),
        ("complex list", dict(target=[0.4 + 1j, 0.2, 0.5]), dict(target=P), IP, "complex"),
        ("complex rotation", dict(target=t, rotation=R + 0j), dict(target=t, **rot), IP, "complex"),
        ("complex q0", dict(target=t, q0=Q0 + 0j), dict(target=t, q0=Q0), IP, "complex"),
        ("bool target", dict(target=np.array([True, False, True])), dict(target=t), IP, "bool"),
        ("bool list", dict(target=[True, False, True]), dict(target=P), IP, "bool"),
        ("object array", dict(target=np.array(P, dtype=object)), dict(target=t), IP, "object"),
        ("ragged", dict(target=[0.4, [0.2], 0.5]), dict(target=P), IP, "real numbers"),
        ("string rotation", dict(target=t, rotation="eye"), dict(target=t, **rot), IP, "string"),
        ("string target", dict(target="0.4 0.2 0.5"), dict(target=t), IP, "string"),
        ("(3, 1) + rotation", dict(target=t.reshape(3, 1), **rot), dict(target=t, **rot), IP, "shape"),
        ("(1, 3) + rotation", dict(target=t.reshape(1, 3), **rot), dict(target=t, **rot), IP, "shape"),
        ("0-d + rotation", dict(target=np.array(0.4), **rot), dict(target=t, **rot), IP, "shape"),
        ("1e200", dict(target=np.array([1e200, 0.0, 0.0])), dict(target=t), OR, "reach"),
        ("1e308 twice", dict(target=np.array([1e308, 1e308, 0.0])), dict(target=t), OR, "reach"),
        ("in mm", dict(target=np.array([400.0, 200.0, 500.0])), dict(target=t), OR, "mm"),
        ("in mm, pose", dict(target=np.array([400.0, 200.0, 500.0]), **rot), dict(target=t, **rot), OR,
         "mm"),
        ("tol=True", dict(target=t, tol=True), dict(target=t, tol=1.0), IP, "tol"),
        ("tol=1e-300", dict(target=t, tol=1e-300), dict(target=t), IP, "tol"),
        ("rot_tol=1e-300", dict(target=t, rot_tol=1e-300, **rot), dict(target=t, **rot), IP, "rot_tol"),
        ("limits=1", dict(target=t, limits=1), dict(target=t, limits=True), IP, "limits"),
        ("restarts=True", dict(target=t, restarts=True), dict(target=t, restarts=1), IP, "restarts"),
        ("seed=1.0", dict(target=t, seed=1.0), dict(target=t, seed=1), IP, "seed"),
    ]


@needs_kernel
@pytest.mark.parametrize("case", _bad_cases(), ids=[c[0] for c in _bad_cases()])
def test_bad_input_is_a_named_error_cold_and_warm(panda, case):
    _, bad, good, error, match = case
    for arm in ("panda", panda):
        _cold()
        with pytest.raises(error, match=match):   # cold: nothing built for these settings
            methods.solve(arm, **bad)
        methods.solve(arm, **good)
        methods.solve(arm, **good)   # warm: the fast path of these settings exists
        with pytest.raises(error, match=match):
            methods.solve(arm, **bad)


@needs_kernel
def test_out_of_reach_is_consistent_with_the_bound(panda):
    """The bound is a true bound (no configuration gets farther), and a target just inside it
    is not refused, only unsolved (panda's links do not stretch to the bound)."""
    rng = np.random.default_rng(0)
    d = [np.linalg.norm(panda.fk(panda.random_configuration(rng)) - panda.reach_center)
         for _ in range(3000)]
    assert max(d) <= panda.reach
    inside = panda.reach_center + np.array([panda.reach - 0.01, 0.0, 0.0])
    res = methods.solve(panda, inside, restarts=2)
    assert not res.converged
    with pytest.raises(methods.errors.OutOfReach):
        methods.solve(panda, panda.reach_center + np.array([panda.reach + 0.01, 0.0, 0.0]))


@needs_kernel
def test_huge_stall_window_is_a_named_error():
    if not hasattr(methods.kernel.methods, "check_budget"):
        pytest.skip("this kernel has no cap on stall_window")
    for _ in range(2):
        with pytest.raises((methods.InvalidParameter, methods.InvalidProblem), match="stall_window"):
            methods.solve("panda", np.array(P), method="kernel-lm:stall_window=1000000000000")


def _same(a, b):
    assert a.method == b.method and a.system == b.system and a.status == b.status
    assert a.counts == b.counts and a.message == b.message and a.params == b.params
    assert a.error == b.error and a.rot_error == b.rot_error and a.wall_time_s == b.wall_time_s
    for f in ("q", "r", "trace_q", "trace_r", "trace_h", "trace_renewed", "trace_secant"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


@needs_kernel
@pytest.mark.parametrize("pose", [False, True])
def test_fast_results_pickle_and_copy(panda, goal, pose):
    from methods.kernel.methods import KernelResult

    rot = goal.rotation.copy() if pose else None
    _cold()
    full = methods.solve(panda, goal.translation.copy(), rotation=rot, seed=2)
    fast = methods.solve(panda, goal.translation.copy(), rotation=rot, seed=2)
    assert isinstance(fast, KernelResult)
    copies = [pickle.loads(pickle.dumps(fast)), copy.deepcopy(fast), copy.copy(fast)]
    for _ in range(3):   # later calls reuse the pool's buffers: the copies must not move
        methods.solve(panda, goal.translation.copy(), rotation=rot, seed=7)
    for c in copies:
        assert type(c) is methods.IKResult
        _same(c, fast)
        np.testing.assert_array_equal(c.q, full.q)
        assert c.status == full.status and c.counts == full.counts
    assert pickle.loads(pickle.dumps(full)).counts == full.counts


@needs_kernel
@pytest.mark.parametrize("method", [None, "lm:w=0.1"])
def test_pose_results_carry_the_rotation_error(panda, method):
    arm = models.load_arm("panda")   # an independent arm object for the check
    rng = np.random.default_rng(8)
    for i in range(6):
        T = panda.placement(panda.random_configuration(rng))
        for _ in range(2):   # full path, then (for the kernel) the fast path
            res = methods.solve(panda, T.translation.copy(), rotation=T.rotation.copy(), seed=i,
                                method=method)
            M = arm.placement(res.q)
            assert res.rot_error == pytest.approx(np.linalg.norm(pin.log3(T.rotation @ M.rotation.T)),
                                                  abs=1e-9)
        assert methods.solve(panda, T.translation.copy(), method=method).rot_error is None


def test_method_specs_wherever_a_name_is():
    m = methods.get("lm:w=0.1:variant=chan-lawrence")
    assert m.params() == methods.get("lm", w=0.1, variant="chan-lawrence").params()
    assert methods.get("lm:w=0.1", alpha=0.5).alpha == 0.5
    assert methods.entry("lm:w=0.1").name == "lm"
    assert "w" in methods.parameters("lm:w=0.1")
    with pytest.raises(methods.InvalidParameter, match="twice"):
        methods.get("lm:w=0.1", w=0.2)
    with pytest.raises(methods.InvalidParameter, match="param=value"):
        methods.get("lm:w")
    with pytest.raises(methods.UnknownParameter):
        methods.get("lm:nope=1")
    with pytest.raises(methods.InvalidParameter):
        methods.get("lm:w=true")
    with pytest.raises(methods.UnknownMethod):
        methods.get("nope:w=1")


def test_method_specs_in_the_toml_method_lists(tmp_path):
    from study.config import ConfigError, load_config

    good = tmp_path / "good.toml"
    good.write_text('[comparison]\nmethods = ["lm:w=0.1", "newton-const"]\n')
    assert load_config(good)["comparison"]["methods"] == ["lm:w=0.1", "newton-const"]
    bad = tmp_path / "bad.toml"
    bad.write_text('[comparison]\nmethods = ["lm:w=true"]\n')
    with pytest.raises((ConfigError, methods.MethodError), match="w"):
        load_config(bad)


@needs_kernel
def test_per_arm_caches_are_bounded(monkeypatch):
    """Many Arm objects solved once each: every cache stays within its bound, and an arm
    nobody else holds is released."""
    from methods.kernel import methods as km

    sm = _sm()
    caches = [sm._SYSTEMS, sm._BOXES, sm._LIMITS, sm._FAST, sm._PACKED, sm._METHODS, km._KERNELS]
    for c in caches:
        monkeypatch.setattr(c, "maxsize", 3)
        c.clear()
    monkeypatch.setattr(sm, "LAST_MAX", 3)
    sm._LAST.clear()
    first = models.load_arm("ur5")
    ref = weakref.ref(first)
    target = first.fk(np.full(6, 0.3))
    methods.solve(first, target)
    methods.solve(first, target, method="lm:w=0.1")   # the Python path's caches too
    del first
    for _ in range(8):
        arm = models.load_arm("ur5")
        methods.solve(arm, target)
        methods.solve(arm, target)
        methods.solve(arm, target, method="lm:w=0.1")
        assert all(len(c) <= 3 for c in caches) and len(sm._LAST) <= 4
    del arm
    gc.collect()
    assert ref() is None


@needs_kernel
def test_every_form_in_threads_equals_a_serial_run(panda):
    """4 threads solving each form on the fast path (warmed up first) give the serial run's q
    bit for bit."""
    import threading

    rng = np.random.default_rng(17)
    calls = []
    fast = [f for f in _forms(pin.SE3.Identity()) if f not in FULL_PATH]
    for i in range(60):
        T = panda.placement(panda.random_configuration(rng))
        forms = _forms(T)
        for f in fast:
            calls.append((*forms[f], i))
    for args, kwargs, i in calls[:len(fast)]:   # build every fast path
        methods.solve(panda, *args, seed=i, **kwargs)
    serial = [methods.solve(panda, *a, seed=i, **kw).q.copy() for a, kw, i in calls]
    out: list = [None] * len(calls)

    def work(k: int) -> None:
        for j in range(k, len(calls), 4):
            a, kw, i = calls[j]
            out[j] = methods.solve(panda, *a, seed=i, **kw).q.copy()

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for a, b in zip(serial, out):
        np.testing.assert_array_equal(a, b)


@needs_kernel
def test_kept_results_in_threads_equal_a_serial_run(panda):
    """4 threads that keep every result (so the pooled buffers are held and each call takes
    the scratch buffer or a new one), switching threads as often as the interpreter allows:
    every result's q, counts and trace equal the serial run's."""
    import threading

    rng = np.random.default_rng(23)
    fast = [f for f in _forms(pin.SE3.Identity()) if f not in FULL_PATH]
    calls = []
    for i in range(40):
        forms = _forms(panda.placement(panda.random_configuration(rng)))
        calls += [(*forms[f], i) for f in fast]
    for args, kwargs, i in calls[:len(fast)]:   # build every fast path
        methods.solve(panda, *args, seed=i, **kwargs)
    serial = [methods.solve(panda, *a, seed=i, **kw) for a, kw, i in calls]
    out: list = [None] * len(calls)

    def work(k: int) -> None:
        for j in range(k, len(calls), 4):
            a, kw, i = calls[j]
            out[j] = methods.solve(panda, *a, seed=i, **kw)

    before = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    try:
        threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(before)
    for a, b in zip(serial, out):
        assert type(b).__name__ == "KernelResult"
        np.testing.assert_array_equal(a.q, b.q)
        assert a.counts == b.counts and a.status == b.status
        np.testing.assert_array_equal(a.trace_q, b.trace_q)
        np.testing.assert_array_equal(a.trace_r, b.trace_r)
