"""``python -m study scaling``: how sweeps scale on the execution engine; prints figures.

Measured in one run, on this machine:

1. **Scaling**: the README's sweep methods on ``--targets`` panda targets, run end to end as
   ``python -m study sweep --jobs 1`` and ``--jobs N`` (fresh processes, fresh folders, the same
   seed).  It prints both wall times (what a user waits for: start-up, cluster, sweep,
   summary and figures), the sweep phase alone (first chunk submitted to last chunk stored),
   their ratios, and whether the rows are identical apart from ``wall_time_s``.
2. **Per-worker start-up**: starting a LocalCluster of N workers, and each worker's context
   set-up (arms, methods, peers such as the Robotics Toolbox) for that sweep.
3. **Per-chunk overhead**: the round trip of empty chunks through the cluster, per chunk;
   and a chunk's SQLite commit in the store.
4. **Arms**: ``--arms-targets`` targets x ``--arms-methods`` x 4 arms on ``--jobs N`` (the
   issue's goal: 10,000 targets in at most 10 minutes on 2 cores); with fewer targets it also
   projects the time of 10,000 from the measured per-target cost.

The defaults are the goal's sizes (a few minutes on a quiet 2-core machine); smaller sizes
give provisional figures.  It asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from . import engine
from .engine.store import Store
from .sweep import (
    KEY, PRELOAD, STORE, MethodSpec, SweepConfig, SweepWorkload, _nonnegative_int, _positive_int,
    read_rows,
)

#: the README's sweep methods
README_METHODS = "newton-const:h=1,lm:w=0.1,nlp-casadi,pink,rtb-lm"
#: the default per-arm sweep methods of ``study run`` without the slow ones (qp-osqp,
#: nlp-casadi and pink take 1.3-5.6 ms per solve, the others 0.15-0.4 ms)
FAST_METHODS = "newton-const:h=1,lm,lm:w=0.1,rtb-lm,rtb-lm:slimit=100"
ARMS = ("panda", "xarm7", "ur5", "kinova")
GOAL_TARGETS = 10_000


@dataclass(frozen=True)
class Empty:
    """A workload whose jobs cost nothing: what is left is the engine's own overhead."""

    def cache_key(self) -> str:
        return "empty"

    def setup(self) -> None:
        return None

    def run(self, ctx: None, job: engine.Job) -> dict:
        return {"method": job[0], "target": job[1]}


def _sweep_cli(out: Path, arm: str, targets: int, methods: str, jobs: int,
               seed: int) -> tuple[float, dict]:
    """Wall time of ``python -m study sweep`` in a fresh process, and the engine's figures."""
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "MPLBACKEND": "Agg",
           "PYTHONPATH": os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "study", "sweep", "--arm", arm, "--targets",
                           str(targets), "--seed", str(seed), "--methods", methods, "--jobs",
                           str(jobs), "--out", str(out)], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"python -m study sweep failed:\n{proc.stderr}")
    with Store(out / STORE, KEY) as s:
        return wall, s.meta().get("last_run", {})


def scaling(base: Path, targets: int, jobs: int, seed: int, log=print) -> None:
    n = len(README_METHODS.split(","))
    log(f"1. Scaling: panda, {targets} targets x {n} methods ({README_METHODS}), seed {seed}; "
        "`python -m study sweep`, end to end")
    w1, s1 = _sweep_cli(base / "jobs1", "panda", targets, README_METHODS, 1, seed)
    wn, sn = _sweep_cli(base / f"jobs{jobs}", "panda", targets, README_METHODS, jobs, seed)
    for label, w, s in ((" --jobs 1", w1, s1), (f" --jobs {jobs}", wn, sn)):
        log(f"  {label}: {w:6.1f} s end to end; sweep phase {s['wall_s']:6.1f} s "
            f"({s['rows'] / s['wall_s']:.0f} rows/s, {s['chunks']} chunks of {s['chunk_jobs']}); "
            f"executor start {s['start_s']:.1f} s")
    log(f"   speed-up --jobs {jobs} over --jobs 1: {w1 / wn:.2f}x end to end, "
        f"{s1['wall_s'] / sn['wall_s']:.2f}x sweep phase (goal >= 1.7x)")
    serial1, serialn = w1 - s1["wall_s"], wn - sn["wall_s"]
    log(f"   outside the sweep phase (imports, method set-up, summary, figures; with --jobs {jobs} "
        f"also waiting for the cluster): {serial1:.1f} s with --jobs 1, {serialn:.1f} s with "
        f"--jobs {jobs}; end to end is at most {w1 / (serial1 + s1['wall_s'] / jobs):.2f}x "
        f"(a free cluster and a perfect split of the sweep phase)")
    a, b = (read_rows(base / d / "sweep.csv").drop(columns="wall_time_s")
            for d in ("jobs1", f"jobs{jobs}"))
    log(f"   rows identical apart from wall_time_s: {'yes' if a.equals(b) else 'NO'} ({len(a)} rows)")


def startup(jobs: int, log=print) -> None:
    specs = tuple(MethodSpec.parse(m) for m in README_METHODS.split(","))
    workload = SweepWorkload(SweepConfig("panda"), specs)
    preload = ["study.sweep", *(m for s in specs for m in PRELOAD.get(s.name, ()))]
    t0 = time.perf_counter()
    with engine.open_executor(jobs, preload=preload) as ex:
        up = time.perf_counter() - t0
        t1 = time.perf_counter()
        futures = [ex.client.submit(engine.warm, workload, workers=[w], pure=False)
                   for w in ex.client.nthreads()]
        setups = [f.result().setup_s for f in futures]
        ready = time.perf_counter() - t1
        log(f"2. Per-worker start-up: a LocalCluster of {jobs} workers is up in {up:.2f} s "
            f"(fork server with the imports, {jobs} worker processes); each worker's set-up "
            f"for the README sweep (arms, system, methods, peers): "
            f"{', '.join(f'{s:.2f}' for s in setups)} s ({ready:.2f} s wall, in parallel)")
        k = 200
        jobs_list = [("empty", i) for i in range(k)]
        engine.run(Empty(), jobs_list[:20], ex, lambda r: None, size=1)  # warm the path
        stats = engine.run(Empty(), jobs_list, ex, lambda r: None, size=1)
        per = stats.wall_s / k
        log(f"3. Per-chunk overhead: {k} empty chunks through {jobs} workers in {stats.wall_s:.2f} s: "
            f"{1e3 * per:.1f} ms per chunk of client throughput, {1e3 * per * jobs:.1f} ms of "
            "worker time per chunk")
    rows = [{"arm": "panda", "task": "position", "method": "m", "target": i, "x": 0.1 * i,
             "q": "0.1 " * 7} for i in range(engine.MAX_CHUNK)]
    with tempfile.TemporaryDirectory() as tmp, Store(Path(tmp) / STORE, KEY) as store:
        t0 = time.perf_counter()
        for c in range(10):
            store.write([{**r, "target": r["target"] + c * len(rows)} for r in rows])
        commit = (time.perf_counter() - t0) / 10
    log(f"   storing a chunk of {len(rows)} rows (one SQLite transaction, synchronous=FULL): "
        f"{1e3 * commit:.1f} ms, on the client while the workers compute")


def arms(base: Path, targets: int, methods: str, jobs: int, seed: int, log=print) -> None:
    n = len(methods.split(","))
    log(f"4. Arms: {targets} targets x {n} methods ({methods}) x {len(ARMS)} arms "
        f"({', '.join(ARMS)}), --jobs {jobs}")
    total, phase = 0.0, 0.0
    for arm in ARMS:
        wall, s = _sweep_cli(base / f"arm_{arm}", arm, targets, methods, jobs, seed)
        total += wall
        phase += s["wall_s"]
        log(f"   {arm:7s}: {wall:6.1f} s end to end (sweep phase {s['wall_s']:.1f} s)")
    log(f"   all {len(ARMS)} arms: {total / 60:.2f} min (goal for {GOAL_TARGETS} targets: <= 10 min)")
    if targets < GOAL_TARGETS:
        fixed = total - phase
        projected = fixed + phase * GOAL_TARGETS / targets
        log(f"   projected for {GOAL_TARGETS} targets (fixed {fixed:.1f} s + sweep phase x "
            f"{GOAL_TARGETS / targets:g}): {projected / 60:.2f} min")


#: the parts of the command, in run order (``--skip`` chooses from them)
PARTS = ("scaling", "startup", "arms")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--targets", type=_positive_int, default=2000,
                   help="panda targets of the scaling run (default 2000)")
    p.add_argument("--jobs", type=_positive_int, default=2, help="workers to compare with 1")
    p.add_argument("--arms-targets", type=_positive_int, default=GOAL_TARGETS,
                   help=f"targets per arm of the 4-arm run (default {GOAL_TARGETS})")
    p.add_argument("--arms-methods", default=FAST_METHODS,
                   help=f"methods of the 4-arm run (default {FAST_METHODS})")
    p.add_argument("--skip", default="",
                   help=f"comma-separated parts to skip, of {', '.join(PARTS)} (default: none)")
    p.add_argument("--seed", type=_nonnegative_int, default=0, help="seed of the targets (default 0)")
    p.add_argument("--out", default=None, help="keep the sweep folders here (default: a temp dir)")


def main(args: argparse.Namespace) -> int:
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    bad = sorted(skip - set(PARTS))
    if bad:
        print(f"python -m study scaling: error: --skip {args.skip!r}: {', '.join(map(repr, bad))} "
              f"is not a part; the parts are {', '.join(PARTS)}", file=sys.stderr)
        return 2
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        print(f"python -m study scaling: error: --out {args.out} is a file, not a folder",
              file=sys.stderr)
        return 2
    log = lambda text: print(text, flush=True)  # noqa: E731
    log(f"python -m study scaling on {os.cpu_count()} core(s), load average "
        f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} (timings drift on a busy machine)")
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(args.out) if args.out else Path(tmp)
        base.mkdir(parents=True, exist_ok=True)
        if "scaling" not in skip:
            scaling(base, args.targets, args.jobs, args.seed, log)
        if "startup" not in skip:
            startup(args.jobs, log)
        if "arms" not in skip:
            arms(base, args.arms_targets, args.arms_methods, args.jobs, args.seed, log)
    return 0
