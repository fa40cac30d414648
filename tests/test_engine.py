"""The execution engine: chunking, the worker cache, in process against a LocalCluster, bad
execution input, the code version, the progress line."""

from __future__ import annotations

import io
import re
import socket
import time
from dataclasses import dataclass

import pytest

from study import engine
from study.engine import EngineError

SETUPS: list[int] = []


@dataclass(frozen=True)
class Squares:
    """A toy workload: a job (label, k) -> {"method", "key", "value": k^2 * factor}."""

    factor: int = 1

    def cache_key(self):
        return ("squares", self.factor)

    def setup(self):
        SETUPS.append(self.factor)
        return {"factor": self.factor}

    def run(self, ctx, job):
        label, k = job
        return {"method": label, "key": k, "value": k * k * ctx["factor"]}


def _jobs(n):
    return [(m, k) for k in range(n) for m in ("a", "b")]


def test_chunks_cover_the_jobs_once_in_order():
    jobs = _jobs(37)
    for size in (1, 5, 74, 100):
        chunks = engine.chunked(jobs, size)
        assert [j for c in chunks for j in c] == jobs
        assert all(1 <= len(c) <= size for c in chunks)
    assert engine.chunk_size(10, 2) == 1
    assert engine.chunk_size(10_000, 2) == 313          # about 16 chunks per worker
    assert engine.chunk_size(10**7, 2) == engine.MAX_CHUNK


def test_in_process_run_builds_the_context_once_per_configuration():
    engine.clear_cache()
    SETUPS.clear()
    got = []
    for factor in (1, 1, 3):
        stats = engine.run(Squares(factor), _jobs(10), engine.InProcess(),
                           lambda r: got.extend(r.rows), size=3)
        assert stats.chunks == 7 and stats.rows == 20
    assert SETUPS == [1, 3]  # the second run with factor 1 used the cached context
    assert [r["value"] for r in got[:4]] == [0, 0, 1, 1]
    assert got[-1] == {"method": "b", "key": 9, "value": 243}


def test_local_cluster_gives_the_same_rows_and_sets_up_once_per_worker():
    ref = []
    engine.run(Squares(2), _jobs(40), engine.InProcess(), lambda r: ref.extend(r.rows))
    got, workers = [], set()

    def take(result):
        got.extend(result.rows)
        workers.add(result.worker)

    with engine.open_executor(2) as ex:
        assert ex.kind == "LocalCluster" and ex.workers() == 2
        assert re.match(r"tcp://127\.0\.0\.1:\d+$", ex.address)
        stats = engine.run(Squares(2), _jobs(40), ex, take, size=4)
    assert stats.chunks == 20 and len(got) == 80
    key = lambda r: (r["key"], r["method"])  # noqa: E731
    assert sorted(got, key=key) == sorted(ref, key=key)
    assert all(w.startswith("tcp://") for w in workers) and set(stats.setup_s) <= workers
    # one context per worker: set-up time reported at most once per worker
    assert 1 <= len(stats.setup_s) <= 2


@pytest.mark.parametrize("jobs,scheduler,message", [
    (0, None, "positive integer"),
    (-2, None, "positive integer"),
    (True, None, "positive integer"),
    (1.5, None, "positive integer"),
    (2, "tcp://127.0.0.1:1", "exclude each other"),
])
def test_bad_jobs(jobs, scheduler, message):
    with pytest.raises(EngineError, match=message):
        engine.open_executor(jobs, scheduler)


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_unreachable_scheduler_is_named_within_the_timeout():
    port = _closed_port()
    t0 = time.monotonic()
    with pytest.raises(EngineError, match=f"cannot connect to tcp://127.0.0.1:{port} within 2 s"):
        engine.open_executor(scheduler=f"127.0.0.1:{port}", connect_timeout=2)
    assert time.monotonic() - t0 < 30  # bounded: it gives up (generous, not a speed test)


def test_code_version_names_the_package_and_the_sources():
    v = engine.code_version()
    assert re.fullmatch(r"\d+\.\d+\.\d+\+[0-9a-f]{12}", v)
    assert engine.code_version() == v


def test_progress_line_shows_targets_and_an_eta():
    out = io.StringIO()
    bar = engine.Progress(10, 2, "targets", stream=out)
    bar.update(5, 0.5)
    bar.close()
    text = out.getvalue()
    assert "5/10 targets" in text and "ETA" in text and text.endswith("\n")


ALLOCATOR_PROBE = r"""
import ctypes, sys
from study import engine

class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
        "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]

def mmapped_while_holding(size):
    n0 = libc.mallinfo2().hblks
    p = libc.malloc(size)
    n = libc.mallinfo2().hblks - n0
    libc.free(p)
    return n

before = mmapped_while_holding(1 << 20)
done = engine.restore_allocator()
again = engine.restore_allocator()
after = mmapped_while_holding(1 << 20)
print(before, done, again, after)
"""


def _allocator_probe(env_value):
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    if env_value is not None:
        env["MALLOC_TRIM_THRESHOLD_"] = env_value
    out = subprocess.run([sys.executable, "-c", ALLOCATOR_PROBE], env=env, capture_output=True,
                         text=True, check=True).stdout.split()
    return int(out[0]), out[1] == "True", out[2] == "True", int(out[3])


def test_workers_started_with_a_trim_threshold_get_the_dynamic_allocator_back():
    """A Dask nanny's MALLOC_TRIM_THRESHOLD_ freezes glibc's mmap threshold at 128 KiB: a
    1 MiB block is then mmapped (counted by mallinfo2().hblks).  After restore_allocator it
    comes from the heap; without the variable the function leaves the allocator alone."""
    import ctypes

    if not hasattr(ctypes.CDLL(None), "mallinfo2"):
        pytest.skip("needs glibc >= 2.33 (mallinfo2)")
    before, done, again, after = _allocator_probe("65536")
    assert (before, done, again) == (1, True, True)
    assert after == 0
    before, done, again, after = _allocator_probe(None)
    assert (done, again) == (False, False)
