"""Sweeps on a real Dask cluster: a ``dask scheduler`` and two ``dask worker`` processes on
127.0.0.1 (loopback only), started and stopped by these tests.

Checked: ``--scheduler`` gives the rows of ``--jobs 1``; a worker killed mid-sweep loses
nothing and duplicates nothing; a worker without the project, or at another code version, is
named by its address and nothing is written.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from study import engine
from study.engine import EngineError
from study.engine.store import Store
from study.sweep import KEY, STORE, read_rows, run_sweep

pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[1]
DASK = str(Path(sys.executable).with_name("dask"))
#: slow enough to kill a worker mid-sweep (h = 0.05 never converges: 21 attempts of 30 updates)
SWEEP = dict(arm="panda", targets=60, seed=3, methods=["newton-const:h=1", "newton-const:h=0.05"])
CLI = ["--arm", "panda", "--targets", "60", "--seed", "3",
       "--methods", "newton-const:h=1,newton-const:h=0.05"]
START_TIMEOUT_S = 90.0


def _numbers(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["wall_time_s"]).sort_values(list(KEY)).reset_index(drop=True)


def _stop(procs: list[subprocess.Popen]) -> None:
    """Terminate each process in turn (workers before their scheduler), kill on a timeout."""
    for p in procs:
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=15)


class Cluster:
    """A scheduler and its workers, all on 127.0.0.1; every process is stopped by :meth:`stop`."""

    def __init__(self, folder: Path):
        self.folder, self.procs, self.workers = folder, [], []
        file = folder / "scheduler.json"
        self.procs.append(subprocess.Popen(
            [DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0",
             "--scheduler-file", str(file), "--idle-timeout", "600"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=folder))
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (file.exists() and file.stat().st_size):
            assert time.monotonic() < deadline, "the scheduler did not start"
            assert self.procs[0].poll() is None, "the scheduler exited"
            time.sleep(0.1)
        self.address = json.loads(file.read_text())["address"]
        assert self.address.startswith("tcp://127.0.0.1:")
        from distributed import Client
        self.client = Client(self.address, timeout=30, set_as_default=False)

    def add_worker(self, with_project: bool = True) -> subprocess.Popen:
        env = dict(os.environ)
        if with_project:
            env["PYTHONPATH"] = str(ROOT)
        else:  # stubs that refuse to import shadow the project, even a pip-installed one
            stubs = self.folder / "no-project"
            for pkg in ("models", "methods", "study"):
                (stubs / pkg).mkdir(parents=True, exist_ok=True)
                (stubs / pkg / "__init__.py").write_text(
                    "raise ImportError('this worker has no ikreform')\n")
            env["PYTHONPATH"] = str(stubs)
        before = set(self.client.nthreads())
        p = subprocess.Popen(
            [DASK, "worker", self.address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny",
             "--no-dashboard", "--death-timeout", "60", "--memory-limit", "0"],
            env=env, cwd=self.folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.procs.append(p)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not set(self.client.nthreads()) - before:
            assert p.poll() is None, "the worker exited"
            assert time.monotonic() < deadline, "the worker did not join"
            time.sleep(0.1)
        p.address = (set(self.client.nthreads()) - before).pop()
        return p

    def remove_worker(self, p: subprocess.Popen, sig: int = signal.SIGTERM) -> None:
        p.send_signal(sig)
        p.wait(timeout=30)
        deadline = time.monotonic() + START_TIMEOUT_S
        while p.address in self.client.nthreads():
            assert time.monotonic() < deadline, "the scheduler still lists the worker"
            time.sleep(0.1)

    def stop(self) -> None:
        try:
            self.client.close()
        finally:
            _stop(self.procs[::-1])


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = None
    try:
        c = Cluster(tmp_path_factory.mktemp("dask"))
        c.workers = [c.add_worker(), c.add_worker()]
        yield c
    finally:
        if c is not None:
            c.stop()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return run_sweep(**SWEEP, out=tmp_path_factory.mktemp("ref"), jobs=1, figures=False)


def _cli(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "study", "sweep", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"})


def test_sweep_on_the_cluster_equals_the_in_process_sweep(cluster, reference, tmp_path):
    out = tmp_path / "remote"
    proc = _cli(*CLI, "--scheduler", cluster.address, "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "60/60 targets" in proc.stderr
    remote = read_rows(out / "sweep.csv")
    pd.testing.assert_frame_equal(_numbers(remote), _numbers(reference), check_exact=True)
    # written in key order: method as listed, then target
    assert list(remote["method"]) == list(reference["method"])
    assert list(remote["target"]) == list(reference["target"])


def test_a_worker_killed_mid_sweep_loses_nothing(cluster, reference, tmp_path):
    victim = cluster.add_worker()
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "study", "sweep", *CLI, "--scheduler", cluster.address,
         "--out", str(out), "--chunk-size", "4", "--fresh"],
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"},
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        committed, busy = 0, []
        while committed == 0 or not busy:  # a chunk stored, one running on the victim: kill
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "no chunk was written"
            time.sleep(0.02)
            busy = list(cluster.client.processing([victim.address]).get(victim.address, ()))
            if (out / STORE).exists():
                try:
                    with Store(out / STORE, KEY) as s:
                        committed = len(s)
                except Exception:  # noqa: BLE001 - being created: try again
                    committed = 0
        cluster.remove_worker(victim, signal.SIGKILL)
        _, err = proc.communicate(timeout=180)
    finally:
        _stop([proc, victim])
    assert proc.returncode == 0, err
    assert committed < 2 * SWEEP["targets"], "the sweep was over before the kill"
    assert any(str(k).startswith("ikreform-chunk-") for k in busy)  # a chunk died with it
    with Store(out / STORE, KEY) as s:
        assert len(s) == 2 * SWEEP["targets"] and s.integrity() == "ok"
        stored = pd.DataFrame(s.rows())
    assert not stored.duplicated(list(KEY)).any()
    pd.testing.assert_frame_equal(_numbers(read_rows(out / "sweep.csv")), _numbers(reference),
                                  check_exact=True)


def test_a_worker_without_the_project_is_named_and_nothing_is_written(cluster, tmp_path):
    bad = cluster.add_worker(with_project=False)
    try:
        out = tmp_path / "new"
        proc = _cli(*CLI, "--scheduler", cluster.address, "--out", str(out))
        assert proc.returncode == 2
        assert f"worker {bad.address} cannot import the project" in proc.stderr
        # the worker's own import error is relayed, with what to do about it
        assert "this worker has no ikreform" in proc.stderr and "pip install -e ." in proc.stderr
        assert not out.exists()
    finally:
        cluster.remove_worker(bad)


def test_a_worker_at_another_code_version_is_refused(cluster, monkeypatch):
    monkeypatch.setattr(engine, "_VERSION", "0.0.0+000000000000")
    with pytest.raises(EngineError, match=r"worker tcp://127\.0\.0\.1:\d+ runs code version"):
        engine.open_executor(scheduler=cluster.address, connect_timeout=30)


def _main(argv: list[str]) -> int:
    from study.__main__ import main

    try:
        return main(argv)
    except SystemExit as exc:  # argparse errors
        return int(exc.code)


def test_unreachable_scheduler_and_jobs_0_write_nothing(tmp_path, capsys):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed once the block ends
    out = tmp_path / "new"
    code = _main(["sweep", *CLI, "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout",
                  "2", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and f"cannot connect to tcp://127.0.0.1:{port} within 2 s" in err
    assert "Traceback" not in err and not out.exists()
    for jobs in ("0", "-1"):
        code = _main(["sweep", *CLI, "--jobs", jobs, "--out", str(out)])
        assert code == 2 and "positive integer" in capsys.readouterr().err and not out.exists()
    with pytest.raises(Exception, match="positive integer"):
        run_sweep(**SWEEP, out=out, jobs=0)
    assert not out.exists()
