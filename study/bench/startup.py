"""``python -m study bench --startup``: how long a new process takes to its first solved target.

Each run starts a fresh interpreter (``sys.executable``) that does what a user's script does,

    import methods
    methods.solve(ARM, TARGET)

and the clock is the parent's, around the whole child process (interpreter start, imports,
numba loading the kernel's machine code from its cache, the solve, exit).  The child also
reports its own split: ``import methods``, then the first ``solve`` call (numba's registries,
the cached kernel, the fast path's first full call).  One untimed run first fills the caches
(numba's machine code, and Python's bytecode where it may be written).

Python's bytecode cache is on (``PYTHONDONTWRITEBYTECODE`` removed from the children's
environment): the project's modules load from their ``__pycache__`` as after ``pip install``
(which compiles them) or any earlier run.  (Where it is set and a checkout has no
``__pycache__``, as in some sandboxes, every process compiles the project's sources again: about
0.1-0.2 s more on a 2-core machine.)

It prints figures; it asserts nothing.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from typing import Any

import pandas as pd

import models

CHILD = """
import json, time
t0 = time.perf_counter()
import methods
t1 = time.perf_counter()
r = methods.solve({arm!r}, {target!r})
t2 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "solve_s": t2 - t1, "converged": bool(r.converged)}}))
"""

#: a reachable position target of each catalog arm (the README's panda example; others: the
#: end position at the middle of the joint ranges)
PANDA_TARGET = [0.4, 0.2, 0.5]


def _target(arm: str) -> list[float]:
    if arm == "panda":
        return list(PANDA_TARGET)
    a = models.load_arm(arm)
    return [float(x) for x in a.placement(0.5 * (a.lower + a.upper)).translation]


def _child(code: str, env: dict[str, str]) -> tuple[float, dict[str, Any]]:
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=False)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"the startup child failed (exit {out.returncode}): {out.stderr.strip()[-800:]}")
    return wall, json.loads(out.stdout.strip().splitlines()[-1])


def child_environment() -> dict[str, str]:
    """This process's environment with Python's bytecode cache on (the module docstring)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def bench_startup(arm: str = "panda", runs: int = 5) -> pd.DataFrame:
    """The wall time of ``runs`` fresh processes to the first solved target (median, min, max)
    and the child's median split (see the module docstring), one row."""
    code = CHILD.format(arm=arm, target=_target(arm))
    env = child_environment()
    _child(code, env)   # untimed: fills the caches
    walls, imports, solves, ok = [], [], [], []
    for _ in range(runs):
        wall, split = _child(code, env)
        walls.append(wall)
        imports.append(split["import_s"])
        solves.append(split["solve_s"])
        ok.append(split["converged"])
    return pd.DataFrame([{"arm": arm, "runs": runs, "median_s": statistics.median(walls),
                          "min_s": min(walls), "max_s": max(walls),
                          "import_methods_s": statistics.median(imports),
                          "first_solve_s": statistics.median(solves), "converged": all(ok)}])


def main_startup(args: Any) -> int:
    """``--startup``: the rows on the first arm of ``--arms``, ``--startup-runs`` processes each."""
    from .reference import machine

    arm = [a for a in args.arms.split(",") if a][0]
    try:
        df = bench_startup(arm, args.startup_runs)
    except (models.ModelError, RuntimeError) as exc:
        print(f"python -m study bench --startup: error: {exc}", file=sys.stderr)
        return 2
    print(f"machine: {machine()}")
    print(f"a new process to its first solved target on {arm} (import methods; methods.solve), "
          f"{args.startup_runs} processes after one untimed one, bytecode cache on; wall clock of the "
          f"whole process [s], the child's own split at the median")
    print(df.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.csv:
        df.to_csv(args.csv, index=False)
    return 0
