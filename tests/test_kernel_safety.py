"""The compiled kernel under threads, Ctrl-C, budgets beyond its caps, time limits, and a
read-only install with a read-only home (its cache directory falls back, never a crash)."""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import methods
import models

pytestmark = pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)

ROOT = Path(__file__).resolve().parents[1]
FAR = [0.95, 0.0, 0.333]   # within panda's reach bound (Arm.reach) but beyond its links: every
#                           attempt fails


@pytest.fixture(scope="module")
def panda():
    return models.load_arm("panda")


def _targets(arm: models.Arm, n: int, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        T = arm.placement(arm.random_configuration(rng))
        out.append((np.array(T.translation), np.ascontiguousarray(T.rotation)))
    return out


def _key(res) -> tuple:
    return (res.q.tobytes(), res.status, res.counts.joint_updates, res.counts.observations,
            res.counts.restarts, res.error)


FORMS = {   # form -> (number of calls, the call)
    "list target (full path)": (1000, lambda p, R, i: methods.solve("panda", p.tolist(), seed=i)),
    "array target (fast path)": (600, lambda p, R, i: methods.solve("panda", p, seed=i)),
    "pose, arrays (fast path)": (400, lambda p, R, i: methods.solve("panda", p, rotation=R, seed=i)),
    "pose, list target": (600, lambda p, R, i: methods.solve("panda", p.tolist(), rotation=R, seed=i)),
    "Python method lm": (24, lambda p, R, i: methods.solve("panda", p.tolist(), method="lm:w=0.1",
                                                           restarts=2, seed=i)),
}


@pytest.mark.parametrize("form", list(FORMS))
def test_four_threads_give_the_serial_results_bit_for_bit(form):
    """Each of 4 threads makes every call (in its own order); every result equals the same
    call made serially: q bit for bit, status, counts, error."""
    calls, solve = FORMS[form]
    cases = _targets(models.load_arm("panda"), calls, 42)
    # a few unreachable targets among them: long solves with restarts
    cases[::25] = [(np.array(FAR), cases[0][1])] * len(cases[::25])
    solve(*cases[1], 1)   # warm: the first call takes the full path (Pinocchio's error, not the kernel's)
    serial = [_key(solve(p, R, i)) for i, (p, R) in enumerate(cases)]
    got: list[dict[int, tuple]] = [{} for _ in range(4)]
    errors: list[BaseException] = []

    def work(t: int) -> None:
        order = np.random.default_rng(t).permutation(len(cases))
        try:
            for i in order.tolist():
                got[t][i] = _key(solve(*cases[i], i))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(t,)) for t in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    for t in range(4):
        bad = [i for i in range(len(cases)) if got[t][i] != serial[i]]
        assert not bad, f"thread {t}: {len(bad)} of {len(cases)} results differ, first at call {bad[:3]}"


SIGINT_SCRIPT = """
import sys, time
import numpy as np
import methods
near = np.array([0.4, 0.2, 0.5])
methods.solve("panda", near, restarts=10**9)   # compiled or loaded; then the fast path
methods.solve("panda", near, restarts=10**9)
target = np.array({far}) if sys.argv[1] == "fast" else {far}
print("ready", flush=True)
try:
    methods.solve("panda", target, restarts=10**9)
except KeyboardInterrupt:
    print(f"interrupted {{time.clock_gettime(time.CLOCK_MONOTONIC):.6f}}", flush=True)
    raise
"""


@pytest.mark.skipif(sys.platform == "win32", reason="SIGINT to a subprocess")
@pytest.mark.parametrize("path", ["fast", "full"])
def test_ctrl_c_ends_a_solve_with_a_billion_restarts_within_2_s(path):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", SIGINT_SCRIPT.format(far=FAR), path], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "ready", proc.stderr.read()
        time.sleep(0.5)   # well inside the compiled loop
        assert proc.poll() is None
        t0 = time.clock_gettime(time.CLOCK_MONOTONIC)   # one clock for both processes
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert "KeyboardInterrupt" in err, err
    assert proc.returncode != 0
    took = float(out.split("interrupted")[1]) - t0   # to the exception, not the interpreter's exit
    assert took < 2.0, f"the solve ended {took:.2f} s after SIGINT"


def test_budgets_beyond_the_caps_are_named_errors(panda):
    from methods.kernel.methods import MAX_ITER, MAX_RESTARTS, MAX_WINDOW

    p = np.array([0.4, 0.2, 0.5])
    with pytest.raises(methods.InvalidProblem, match="restarts"):
        methods.solve(panda, p, restarts=MAX_RESTARTS + 1)
    with pytest.raises(methods.InvalidProblem, match="restarts"):
        methods.solve(panda, p, restarts=2 ** 63 - 1)
    with pytest.raises(methods.InvalidProblem, match="max_iter"):
        methods.solve(panda, p, max_iter=MAX_ITER + 1)
    for spec in (f"kernel-lm:stall_window={10 ** 12}", f"kernel-lm:pose_stall_window={MAX_WINDOW + 1}",
                 f"kernel-lm:restarts={MAX_RESTARTS + 1}"):
        with pytest.raises(methods.InvalidParameter, match="window|restarts"):
            methods.solve(panda, p, method=spec)
    with pytest.raises(methods.InvalidParameter, match="stall_window"):
        methods.get("kernel-lm", stall_window=10 ** 12)
    with pytest.raises(methods.InvalidParameter, match="seed"):
        methods.get("kernel-lm", seed=2 ** 64)
    # at the caps: accepted (and a reachable target still converges at once)
    assert methods.solve(panda, p, restarts=MAX_RESTARTS, method=f"kernel-lm:stall_window={MAX_WINDOW}",
                         max_iter=50).converged


def test_the_time_limit_ends_a_kernel_method_with_a_billion_restarts(panda):
    problem = methods.Problem(panda.lower * 0.5 + panda.upper * 0.5, FAR, max_iter=30,
                              time_limit=0.3)
    t0 = time.perf_counter()
    res = methods.get("kernel-lm", restarts=10 ** 9).solve(problem, methods.make_system(panda))
    took = time.perf_counter() - t0
    assert res.status is methods.Status.TIME_LIMIT and "time limit" in res.message
    assert 0.3 <= took < 1.5 and res.counts.restarts > 10


def test_the_time_limit_ends_an_average_of_many_readings():
    """repeats = 10**8 readings averaged near the target: the solve's time limit holds."""
    arm = models.load_arm("paper")
    q = np.radians([30, 45, 30, 15])
    system = methods.make_system(arm, "unknown", noise=1e-4, seed=3, repeats=10 ** 8)
    problem = methods.Problem(q, arm.fk(q), tol=1e-3, max_iter=30, time_limit=0.5)
    t0 = time.perf_counter()
    res = methods.get("newton-const", h=1.0).solve(problem, system)
    took = time.perf_counter() - t0
    assert 0.5 <= took < 2.5, took   # it averaged (the start is at the target) until the limit
    assert 10 < res.counts.observations < 10 ** 8


# ---------------------------------------------------------------- a read-only install

READ_ONLY_SCRIPT = """
import sys, time
t0 = time.perf_counter()
import numpy as np
import methods
from methods.kernel import cache
res = methods.solve("panda", np.array([0.4, 0.2, 0.5]))
print("dir", cache.DIRECTORY, "cache", cache.CACHE, "writable in tree", cache.writable(cache.IN_TREE))
print("converged", res.converged, "took", round(time.perf_counter() - t0, 2))
print("imported", methods.__file__)
"""


def _install_copy(dst: Path, prebuilt: bool) -> Path:
    """A copy of the packages (methods, models), with the kernel's compiled cache or not."""
    from methods.kernel import cache

    cache.load()
    ignore = shutil.ignore_patterns("__pycache__")
    for pkg in ("methods", "models"):
        shutil.copytree(ROOT / pkg, dst / pkg, ignore=ignore)
    if prebuilt:
        pyc = dst / "methods" / "kernel" / "__pycache__"
        pyc.mkdir()
        source = cache.DIRECTORY or cache.IN_TREE
        files = list(Path(source).glob("_jit.*.nb[ic]"))
        assert files, f"no compiled cache in {source}"
        for f in files:
            shutil.copy2(f, pyc / f.name)
        from methods import numba_cache   # the fixed-order linear algebra's cache too
        linalg_src = ROOT / "methods" / "linalg.py"
        linalg_dir = numba_cache.prepare(linalg_src)[1] or numba_cache.in_tree(linalg_src)
        (dst / "methods" / "__pycache__").mkdir()
        for f in Path(linalg_dir).glob("linalg.*.nb[ic]"):
            shutil.copy2(f, dst / "methods" / "__pycache__" / f.name)
    return dst


def _run_read_only(read_only: list[Path], env: dict[str, str]) -> subprocess.CompletedProcess:
    """The script with the directories ``read_only`` not writable: a read-only bind mount in
    a private mount namespace as root (root writes through file modes), else file modes."""
    py = [sys.executable, "-c", READ_ONLY_SCRIPT]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        if shutil.which("unshare") is None or shutil.which("mount") is None:
            pytest.skip("root without unshare/mount: cannot make a read-only directory")
        mounts = " && ".join(f"mount --bind {shlex.quote(str(p))} {shlex.quote(str(p))} && "
                             f"mount -o remount,bind,ro {shlex.quote(str(p))}" for p in read_only)
        cmd = ["unshare", "-m", "sh", "-c", f"{mounts} && exec {shlex.join(py)}"]
        probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
        if probe.returncode != 0:
            pytest.skip(f"unshare -m is not permitted here: {probe.stderr.decode()[:200]}")
    else:
        for p in read_only:
            for d, _, fs in os.walk(p):
                for f in fs:
                    os.chmod(Path(d) / f, 0o444)
                os.chmod(d, 0o555)
        cmd = py
    try:
        return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600,
                              cwd=env["TMPDIR"])   # not the checkout: only the copy imports
    finally:
        if cmd is py:
            for p in read_only:
                for d, _, _ in os.walk(p):
                    os.chmod(d, 0o755)


def _env(tmp: Path, install: Path, home: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_CACHE", "XDG_CACHE"))}
    env.update(PYTHONPATH=str(install), HOME=str(home), TMPDIR=str(tmp / "tmp"),
               PYTHONDONTWRITEBYTECODE="1")
    (tmp / "tmp").mkdir(exist_ok=True)
    return env


def test_read_only_install_with_a_prebuilt_cache_loads_it_without_compiling(tmp_path):
    install = _install_copy(tmp_path / "site", prebuilt=True)
    home = tmp_path / "home"
    home.mkdir()
    out = _run_read_only([install, home], _env(tmp_path, install, home))
    assert out.returncode == 0, out.stderr
    assert "converged True" in out.stdout and "writable in tree False" in out.stdout, out.stdout
    assert f"imported {install}" in out.stdout, out.stdout   # the copy, not the checkout
    assert "compiling" not in out.stderr, out.stderr   # the copy of the pre-built cache loaded
    assert str(tmp_path / "tmp") in out.stdout   # home read-only: the temporary directory


def test_read_only_install_and_home_compile_once_into_a_temporary_cache(tmp_path):
    install = _install_copy(tmp_path / "site", prebuilt=False)
    home = tmp_path / "home"
    home.mkdir()
    env = _env(tmp_path, install, home)
    first = _run_read_only([install, home], env)
    assert first.returncode == 0, first.stderr
    assert "converged True" in first.stdout and f"imported {install}" in first.stdout, first.stdout
    assert "compiling the numba kernel" in first.stderr and "compiled in" in first.stderr, first.stderr
    assert str(tmp_path / "tmp") in first.stdout
    again = _run_read_only([install, home], env)   # a later process: loaded, not compiled
    assert again.returncode == 0 and "converged True" in again.stdout, again.stderr
    assert "compiling" not in again.stderr, again.stderr
