"""Execution engine: runs a list of jobs in process, on a Dask ``LocalCluster``, or on a
running Dask cluster by address, with the same rows whatever the execution.

What it runs is a *workload*: a picklable object with

- ``setup() -> context``: the expensive part (arms, methods, peers, compiled kernels), run once
  per worker thread and kept between tasks in a module-level cache keyed by
  ``workload.cache_key()`` (a worker serves many tasks, and many sweeps, from it);
- ``run(context, job) -> dict``: one row for one job, a ``(method spec, scenario key)`` pair.
  Optionally ``run_batch(context, jobs) -> list[dict]``: a chunk's rows in job order, for a
  workload that solves some jobs together (the sweep's ``/many`` rows); the same rows as
  ``run`` one job at a time would give, but for timing.
  A row must depend on the job only (never on which worker ran it, or what ran before), so
  ``--jobs 1``, ``--jobs N`` and a remote cluster give the same rows.

Jobs travel in *chunks* (consecutive slices of the job list, :func:`chunk_size` jobs each) so
scheduling is paid once per chunk, not once per job.  :func:`run` streams each chunk's rows to a
callback as the chunk completes (the caller writes them to its store in one transaction);
with Dask a chunk whose worker dies is rerun by Dask on another worker, and the client receives
every chunk exactly once.

Executors (:func:`open_executor`): ``jobs == 1`` is a plain in-process loop, the reference;
``jobs > 1`` starts a ``LocalCluster`` of that many single-threaded worker processes on
127.0.0.1 and closes it at the end; ``scheduler="tcp://host:8786"`` connects to a cluster
started with ``dask scheduler`` and ``dask worker ADDRESS``.  On connecting, every worker is
probed: it must import this project, at the client's :func:`code_version` (a worker that
cannot is named by its address).  Workers of a real cluster need the same code installed
(``pip install -e .`` of the same checkout); workers started from a shell that has the
project on ``PYTHONPATH`` inherit it.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import math
import os
import sys
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Hashable, Iterator, Protocol, Sequence

#: a job: (method spec label, scenario key)
Job = tuple[str, Hashable]

#: seconds to wait for a scheduler to answer, and for a first worker to join it
CONNECT_TIMEOUT_S = 10.0
WORKER_TIMEOUT_S = 60.0
#: chunk sizing: about this many chunks per worker, within [1, MAX_CHUNK] jobs each
CHUNKS_PER_WORKER = 16
MAX_CHUNK = 400
#: worker contexts kept per process (a remote worker serves many sweeps)
CACHE_SIZE = 8


class EngineError(Exception):
    """Bad execution input (jobs, scheduler address) or a cluster that cannot run the jobs."""


class Workload(Protocol):
    def cache_key(self) -> Hashable: ...

    def setup(self) -> Any: ...

    def run(self, context: Any, job: Job) -> dict[str, Any]: ...


# ----------------------------------------------------------------------------- code version
_VERSION: str | None = None


def _package_version(root: Path) -> str:
    try:
        from importlib.metadata import PackageNotFoundError, version
        try:
            return version("ikreform")
        except PackageNotFoundError:
            pass
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10
            import tomli as tomllib
        with (root / "pyproject.toml").open("rb") as fh:
            return str(tomllib.load(fh)["project"]["version"])
    except Exception:  # noqa: BLE001 - no metadata and no pyproject: the hash still tells
        return "unknown"


def code_version() -> str:
    """``VERSION+HASH``: the package version and the first 12 hex digits of the SHA-256 of the
    ``models/`` and ``methods/`` sources (every ``.py`` and ``.urdf`` file, by relative path),
    the code that makes the numbers.  Computed once per process."""
    global _VERSION
    if _VERSION is None:
        h = hashlib.sha256()
        root = None
        for package in ("models", "methods"):
            spec = importlib.util.find_spec(package)
            base = Path(next(iter(spec.submodule_search_locations)))  # type: ignore[union-attr]
            root = base.parent
            files = sorted(p for p in base.rglob("*") if p.suffix in (".py", ".urdf")
                           and "__pycache__" not in p.parts)
            for p in files:
                h.update(p.relative_to(root).as_posix().encode() + b"\0")
                h.update(p.read_bytes() + b"\0")
        _VERSION = f"{_package_version(root)}+{h.hexdigest()[:12]}"  # type: ignore[arg-type]
    return _VERSION


# ----------------------------------------------------------------------------- worker side
#: glibc ``mallopt`` parameters, and the values set in a worker started with
#: ``MALLOC_TRIM_THRESHOLD_`` (the ceilings glibc's dynamic thresholds reach on 64-bit Linux)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
TRIM_THRESHOLD, MMAP_THRESHOLD = 64 << 20, 32 << 20
_ALLOCATOR_SET = False


def restore_allocator() -> bool:
    """Undo, in this process, what ``MALLOC_TRIM_THRESHOLD_`` does to glibc's allocator; True
    if it did (the variable is set and the C library has ``mallopt``).

    A Dask nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (its
    ``distributed.nanny.pre-spawn-environ``, so that idle workers return memory).  Setting it
    also freezes glibc's mmap threshold at 128 KiB: every allocation of that size or more becomes
    an ``mmap``/``munmap`` pair with fresh zeroed pages.  IPOPT allocates like that on every
    solve; ``nlp-casadi`` on panda took 1.37x as long in one process with the variable set, and
    1.58x in each of two concurrent workers (the other methods 3-10 % longer).  With the
    thresholds at glibc's own dynamic ceilings (``M_MMAP_THRESHOLD`` 32 MiB, ``M_TRIM_THRESHOLD``
    64 MiB) it is back to its time without the variable.  A sweep's worker holds a few MB, so
    nothing is lost by keeping them.  Called by :func:`context` in a Dask worker, before its
    first context is built (an in-process run leaves the caller's own setting alone)."""
    global _ALLOCATOR_SET
    if _ALLOCATOR_SET or "MALLOC_TRIM_THRESHOLD_" not in os.environ:
        return _ALLOCATOR_SET
    try:
        import ctypes
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):  # not glibc: the variable means nothing there
        return False
    _ALLOCATOR_SET = bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
                          and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD))
    return _ALLOCATOR_SET


_CONTEXTS: OrderedDict[tuple[int, Hashable], Any] = OrderedDict()
_CONTEXTS_LOCK = threading.Lock()


def context(workload: Workload) -> tuple[Any, float]:
    """The workload's context for this thread, from the cache or built now; and the seconds
    spent building it (0 from the cache).  One context per thread: contexts hold mutable
    state (Pinocchio data, solver caches) that threads must not share."""
    key = (threading.get_ident(), workload.cache_key())
    with _CONTEXTS_LOCK:
        if key in _CONTEXTS:
            _CONTEXTS.move_to_end(key)
            return _CONTEXTS[key], 0.0
    if _worker_address() != "in-process":   # a Dask worker (in this process: the user's call)
        restore_allocator()
    t0 = time.perf_counter()
    ctx = workload.setup()
    setup_s = time.perf_counter() - t0
    with _CONTEXTS_LOCK:
        _CONTEXTS[key] = ctx
        while len(_CONTEXTS) > CACHE_SIZE:
            _CONTEXTS.popitem(last=False)
    return ctx, setup_s


def clear_cache() -> None:
    with _CONTEXTS_LOCK:
        _CONTEXTS.clear()


def _worker_address() -> str:
    if "distributed" in sys.modules:
        try:
            from distributed import get_worker
            return str(get_worker().address)
        except ValueError:  # not inside a Dask worker
            pass
    return "in-process"


@dataclass
class ChunkResult:
    """What a worker sends back for a chunk: its rows (in job order) and how it went."""

    index: int
    rows: list[dict[str, Any]]
    worker: str
    code_version: str
    setup_s: float      # building the context for this chunk (0: cached)
    compute_s: float    # running the chunk's jobs


def run_chunk(workload: Workload, jobs: Sequence[Job], index: int) -> ChunkResult:
    """Run one chunk on this worker (the task a Dask worker executes)."""
    ctx, setup_s = context(workload)
    t0 = time.perf_counter()
    batch = getattr(workload, "run_batch", None)
    rows = batch(ctx, jobs) if batch is not None else [workload.run(ctx, job) for job in jobs]
    return ChunkResult(index, rows, _worker_address(), code_version(), setup_s,
                       time.perf_counter() - t0)


def warm(workload: Workload) -> ChunkResult:
    """Build the workload's context on this worker ahead of its first chunk (no rows)."""
    return run_chunk(workload, (), -1)


def _probe_function() -> Callable[[], dict[str, Any]]:
    """A function that tells whether a worker can import this project, and at which code
    version.  It is defined inside this function so that Dask ships it by value: a worker
    without the project can still run it and say so."""

    def probe() -> dict[str, Any]:
        import importlib
        import os
        import sys

        info: dict[str, Any] = {"python": sys.executable, "pid": os.getpid()}
        try:
            engine = importlib.import_module("study.engine")
            info["code_version"] = engine.code_version()
        except Exception as exc:  # noqa: BLE001 - reported to the client with the address
            info["error"] = f"{type(exc).__name__}: {exc}"
        return info

    return probe


# ----------------------------------------------------------------------------- executors
class InProcess:
    """The reference: every chunk in this process, one after the other."""

    kind = "in process"
    address = "in-process"
    start_s = 0.0

    def workers(self) -> int:
        return 1

    def warm(self, workload: Workload) -> None:
        pass

    def map(self, workload: Workload, chunks: Sequence[Sequence[Job]]) -> Iterator[ChunkResult]:
        for k, chunk in enumerate(chunks):
            yield run_chunk(workload, chunk, k)

    def close(self) -> None:
        pass

    def __enter__(self) -> InProcess:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class DaskExecutor:
    """Chunks as Dask tasks, at most a few per worker thread in flight, results as completed."""

    def __init__(self, client: Any, cluster: Any = None, start_s: float = 0.0):
        self.client, self.cluster, self.start_s = client, cluster, start_s
        self.kind = "LocalCluster" if cluster is not None else "cluster"
        self.address = str(client.scheduler.address)
        self._warm: list[Any] = []

    def workers(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def warm(self, workload: Workload) -> None:
        """Build the context on every worker now, while the client is still busy."""
        self._warm = [self.client.submit(warm, workload, workers=[w], pure=False,
                                         key=f"ikreform-warm-{k}-{os.urandom(4).hex()}")
                      for k, w in enumerate(self.client.nthreads())]

    def map(self, workload: Workload, chunks: Sequence[Sequence[Job]]) -> Iterator[ChunkResult]:
        from distributed import as_completed

        if not chunks:
            return
        tag = os.urandom(4).hex()
        client = self.client

        def submit(k: int) -> Any:
            return client.submit(run_chunk, workload, list(chunks[k]), k, pure=False,
                                 key=f"ikreform-chunk-{tag}-{k}")

        window = 3 * self.workers() + 2
        nxt = min(window, len(chunks))
        pending = as_completed([submit(k) for k in range(nxt)], loop=client.loop)
        for fut in pending:
            try:
                result = fut.result()
            except Exception as exc:
                raise self._explain(exc) from exc
            fut.release()
            if nxt < len(chunks):
                pending.add(submit(nxt))
                nxt += 1
            yield result

    def _explain(self, exc: BaseException) -> EngineError:
        name = type(exc).__name__
        if name == "KilledWorker":
            return EngineError(f"a chunk lost its worker too many times on {self.address} "
                               f"({exc}); the rows written so far are kept, rerun to resume")
        if isinstance(exc, ModuleNotFoundError):
            return EngineError(f"a worker of {self.address} cannot import the project ({exc}); "
                               "install the same code on every worker (pip install -e .)")
        return EngineError(f"a chunk failed on {self.address}: {name}: {exc}")

    def close(self) -> None:
        for f in self._warm:
            f.release()
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def check_jobs(jobs: int | None, scheduler: str | None) -> int:
    """The number of local workers: ``jobs``, or every core when None; refuses 0, negatives
    and non-integers, and ``jobs`` together with ``scheduler`` (a cluster's workers are
    started with ``dask worker``, not by the study)."""
    if scheduler is not None:
        if jobs is not None:
            raise EngineError("--jobs and --scheduler exclude each other: the workers of a "
                              "cluster are the ones started with `dask worker ADDRESS`")
        return 0
    if jobs is None:
        return os.cpu_count() or 1
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise EngineError(f"--jobs must be a positive integer (worker processes), got {jobs!r}")
    return jobs


#: the address schemes a scheduler may be reached by
SCHEMES = ("tcp", "tls")


def check_scheduler(scheduler: str, connect_timeout: float = CONNECT_TIMEOUT_S) -> str:
    """The full address of ``scheduler`` (``HOST:PORT`` means ``tcp://HOST:PORT``), once a
    socket opens to it within ``connect_timeout`` seconds; else an :class:`EngineError` naming
    the address.  Checked before a Dask client exists, so that a failed connection leaves no
    half-made client behind (its clean-up printed a traceback seconds later)."""
    import socket
    from urllib.parse import urlsplit

    address = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    parts = urlsplit(address)
    if parts.scheme not in SCHEMES:
        raise EngineError(f"--scheduler {scheduler}: the scheme {parts.scheme!r} is not supported "
                          f"here; give {' or '.join(s + '://HOST:PORT' for s in SCHEMES)}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise EngineError(f"--scheduler {scheduler}: {exc}") from exc
    if not host or port is None:
        raise EngineError(f"--scheduler {scheduler}: give HOST:PORT, e.g. tcp://127.0.0.1:8786")
    try:
        with socket.create_connection((host, port), timeout=connect_timeout):
            pass
    except OSError as exc:
        raise EngineError(f"cannot connect to {address} within {connect_timeout:g} s: {exc} "
                          "(is `dask scheduler` running there?)") from exc
    return address


def _forkserver(preload: Sequence[str]) -> dict[str, str | None]:
    """Local workers fork from a server process that imported ``preload`` once, instead of
    each importing everything (Python's ``forkserver``; Dask's default ``spawn`` would also
    re-run the client's ``__main__`` in every worker).  A method chosen in Dask's config
    (``distributed.worker.multiprocessing-method``) other than the default is left alone."""
    import multiprocessing

    import dask

    if dask.config.get("distributed.worker.multiprocessing-method", "spawn") != "spawn":
        return {}
    dask.config.set({"distributed.worker.multiprocessing-method": "forkserver"})
    import distributed.utils as du

    if not getattr(du, "_forkserver_preload_set", True):  # else Dask sets its own list
        multiprocessing.get_context("forkserver").set_forkserver_preload(
            ["distributed", "study.engine", *preload])
        du._forkserver_preload_set = True
    # The fork server imports numpy (and its BLAS) before Dask can set a worker's
    # environment, so single-threaded BLAS and OpenMP must be in the server's own: one thread
    # per worker process, as Dask gives spawned workers (else the workers' thread pools fight
    # over the cores).  The server starts from this environment with the first worker; the
    # caller restores it (returned: the values before) once the cluster is up.
    before = {}
    for name, value in dask.config.get("distributed.nanny.pre-spawn-environ", {}).items():
        before[name] = os.environ.get(name)
        os.environ.setdefault(name, str(value))
    return before


def open_executor(jobs: int | None = None, scheduler: str | None = None, *,
                  connect_timeout: float = CONNECT_TIMEOUT_S,
                  worker_timeout: float = WORKER_TIMEOUT_S,
                  preload: Sequence[str] = ()) -> InProcess | DaskExecutor:
    """An executor for ``jobs`` local workers, or for the cluster at ``scheduler``.

    ``preload``: modules local workers should start with (imported once, see
    :func:`_forkserver`; a module that fails to import is skipped).

    Raises :class:`EngineError` for bad ``jobs``, a scheduler that does not answer within
    ``connect_timeout`` seconds, no worker within ``worker_timeout``, or a worker that cannot
    import the project or runs another code version (named by its address).  Nothing is
    left running when it raises.
    """
    n = check_jobs(jobs, scheduler)
    if n == 1:
        return InProcess()
    t0 = time.perf_counter()
    from distributed import Client, LocalCluster

    if scheduler is None:
        before = _forkserver(preload)
        try:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None,
                                   silence_logs=logging.ERROR)
        finally:
            for name, value in before.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
        try:
            client = Client(cluster, set_as_default=False)
        except BaseException:
            cluster.close()
            raise
        ex = DaskExecutor(client, cluster)
    else:
        address = check_scheduler(scheduler, connect_timeout)
        try:
            client = Client(address, timeout=connect_timeout, set_as_default=False)
        except Exception as exc:  # noqa: BLE001 - whatever distributed raises, named here
            raise EngineError(f"cannot connect to {address} within {connect_timeout:g} s: "
                              f"{type(exc).__name__}: {exc}") from exc
        ex = DaskExecutor(client)
    try:
        _check_workers(ex, worker_timeout)
    except BaseException:
        ex.close()
        raise
    ex.start_s = time.perf_counter() - t0
    return ex


class Starting:
    """:func:`open_executor` in a background thread, so that a cluster starts (and its workers
    import) while the client does its own set-up.  :meth:`get` waits for it and returns the
    executor (or raises the error it met); :meth:`close` closes whatever it started."""

    def __init__(self, *args: Any, **kwargs: Any):
        self._result: Any = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._open, args=args, kwargs=kwargs,
                                        name="ikreform-executor-start", daemon=True)
        self._thread.start()

    def _open(self, *args: Any, **kwargs: Any) -> None:
        try:
            self._result = open_executor(*args, **kwargs)
        except BaseException as exc:  # noqa: BLE001 - handed to the caller by get()
            self._error = exc

    def get(self) -> InProcess | DaskExecutor:
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._result

    def close(self) -> None:
        self._thread.join()
        if self._result is not None:
            self._result.close()


def _check_workers(ex: DaskExecutor, worker_timeout: float) -> None:
    try:
        ex.client.wait_for_workers(1, timeout=worker_timeout)
    except TimeoutError as exc:
        raise EngineError(f"no worker joined {ex.address} within {worker_timeout:g} s; start "
                          f"some with: dask worker {ex.address}") from exc
    mine = code_version()
    for address, info in sorted(ex.client.run(_probe_function()).items()):
        if "error" in info:
            raise EngineError(
                f"worker {address} cannot import the project ({info['error']}; its Python is "
                f"{info['python']}); install the same code on every worker (pip install -e .) "
                "or start it with the project on PYTHONPATH")
        if info["code_version"] != mine:
            raise EngineError(
                f"worker {address} runs code version {info['code_version']}, this client "
                f"{mine}; install the same code on every worker (pip install -e .)")


# ----------------------------------------------------------------------------- the run
def chunk_size(n_jobs: int, n_workers: int) -> int:
    """Jobs per chunk: about :data:`CHUNKS_PER_WORKER` chunks per worker (for balance at the
    end of a run), at most :data:`MAX_CHUNK` jobs (for bounded loss on a crash and a moving
    progress bar), at least 1."""
    return max(1, min(MAX_CHUNK, math.ceil(n_jobs / (max(1, n_workers) * CHUNKS_PER_WORKER))))


def chunked(jobs: Sequence[Job], size: int) -> list[list[Job]]:
    return [list(jobs[k:k + size]) for k in range(0, len(jobs), size)]


@dataclass
class RunStats:
    """How a run went: figures for benchmarks and logs."""

    executor: str
    workers: int
    chunks: int = 0
    chunk_jobs: int = 0
    rows: int = 0
    start_s: float = 0.0            # starting / connecting the executor
    wall_s: float = 0.0             # from the first submission to the last chunk received
    compute_s: list[float] = field(default_factory=list)     # per chunk, on its worker
    setup_s: dict[str, float] = field(default_factory=dict)  # per worker, context builds

    def as_dict(self) -> dict[str, Any]:
        return {"executor": self.executor, "workers": self.workers, "chunks": self.chunks,
                "chunk_jobs": self.chunk_jobs, "rows": self.rows, "start_s": self.start_s,
                "wall_s": self.wall_s, "compute_s": sum(self.compute_s),
                "setup_s": dict(self.setup_s)}


def run(workload: Workload, jobs: Sequence[Job], executor: InProcess | DaskExecutor,
        on_chunk: Callable[[ChunkResult], None], *, size: int | None = None) -> RunStats:
    """Run ``jobs`` in chunks of ``size`` (default :func:`chunk_size`) on ``executor``;
    ``on_chunk`` receives every chunk once, as it completes.  A chunk from a worker at
    another code version raises :class:`EngineError` before its rows reach ``on_chunk``."""
    n_workers = executor.workers()
    size = chunk_size(len(jobs), n_workers) if size is None else int(size)
    if size < 1:
        raise EngineError(f"chunk size must be a positive integer, got {size}")
    chunks = chunked(jobs, size)
    stats = RunStats(executor.kind, n_workers, len(chunks), size, start_s=executor.start_s)
    mine = code_version()
    t0 = time.perf_counter()
    for result in executor.map(workload, chunks):
        if result.code_version != mine:
            raise EngineError(f"worker {result.worker} runs code version {result.code_version}, "
                              f"this client {mine}; install the same code on every worker")
        if result.setup_s:
            stats.setup_s[result.worker] = stats.setup_s.get(result.worker, 0.0) + result.setup_s
        stats.compute_s.append(result.compute_s)
        stats.rows += len(result.rows)
        on_chunk(result)
    stats.wall_s = time.perf_counter() - t0
    return stats


class Progress:
    """One line on stderr, rewritten at most 5 times a second:
    ``[#######.......] 240/1000 targets, 12.3 s, ETA 38 s``.  The ETA extrapolates the rate
    of this run's work (``fraction`` done of what was left at the start)."""

    def __init__(self, total: int, done: int = 0, unit: str = "targets", enabled: bool = True,
                 width: int = 30, stream: Any = None):
        self.total, self.done, self.unit, self.enabled = max(1, total), done, unit, enabled
        self.width, self.stream = width, stream if stream is not None else sys.stderr
        self.t0, self.last, self.fraction = time.perf_counter(), 0.0, 0.0
        self.drawn: tuple[int, float] | None = None

    def update(self, done: int, fraction: float) -> None:
        self.done, self.fraction = done, fraction
        now = time.perf_counter()
        if self.enabled and (now - self.last > 0.2 or fraction >= 1.0):
            self.last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        self.drawn = (self.done, self.fraction)
        elapsed = now - self.t0
        k = int(self.width * self.done / self.total)
        eta = (f", ETA {elapsed * (1 - self.fraction) / self.fraction:.0f} s"
               if 0 < self.fraction < 1 else "")
        self.stream.write(f"\r[{'#' * k}{'.' * (self.width - k)}] {self.done}/{self.total} "
                          f"{self.unit}, {elapsed:.1f} s{eta}")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            if self.drawn != (self.done, self.fraction):
                self._draw(time.perf_counter())
            self.stream.write("\n")
            self.stream.flush()
