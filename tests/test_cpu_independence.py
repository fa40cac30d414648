"""The same numbers on every CPU: suite runs that the BLAS kernel used to change (long or
failing runs of corridor-qp, corridor-line and the Broyden system) give identical rows, bit
for bit, under OpenBLAS's Haswell and Prescott kernels (``OPENBLAS_CORETYPE`` lets one x86-64
machine stand in for another)."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import pytest

# (arm, evaluation scenario, system, method): each of these rows of suite/runs.csv differed
# between the two kernels before methods.linalg (counts and status, e.g. 30 vs 114 updates)
CASES = [
    ("paper", 2, "broyden", "corridor-qp"),
    ("panda", 3, "known", "corridor-qp"),
    ("paper", 25, "broyden", "corridor-line"),
]

_SCRIPT = """
import ctypes, glob, json, os, sys
import numpy as np
from study.suites import suite
from study.config import load_config

def corename():
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), "..", "numpy.libs", "*openblas*.so*"))
    for lib in libs:
        for sym in ("scipy_openblas_get_corename64_", "openblas_get_corename"):
            f = getattr(ctypes.CDLL(lib), sym, None)
            if f is not None:
                f.restype = ctypes.c_char_p
                return f().decode()
    return ""

cfg = load_config()
unknown, samples = dict(cfg["unknown"]), int(cfg["suite"]["deviation_samples"])
rows = []
for arm, index, system, name in json.loads(sys.argv[1]):
    sc = suite.scenarios(cfg, arm, "evaluation")[index]
    row = suite.run_one(sc, name, {}, system, unknown, samples)
    row.pop("wall_time_s")
    rows.append(row)
a = np.random.default_rng(1).normal(size=(3, 7))
json.dump({"core": corename(), "blas_dot": float(a[0] @ a[0]).hex(), "rows": rows}, sys.stdout)
"""


def _run(coretype: str) -> dict:
    env = dict(os.environ, OPENBLAS_CORETYPE=coretype)
    proc = subprocess.run([sys.executable, "-c", _SCRIPT, json.dumps(CASES)], capture_output=True,
                          text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"),
                    reason="OPENBLAS_CORETYPE names x86-64 kernels")
def test_suite_rows_equal_under_two_blas_kernels():
    haswell, prescott = _run("Haswell"), _run("Prescott")
    if not haswell["core"] or haswell["core"] == prescott["core"]:
        pytest.skip(f"numpy's OpenBLAS does not switch kernels here ({haswell['core']!r})")
    if haswell["blas_dot"] == prescott["blas_dot"]:   # a length-7 dot product in numpy
        pytest.skip("the two kernels give numpy the same bits on the probe: nothing to show")
    # the kernels differ in numpy's own arithmetic, and not in the methods' results
    assert len(haswell["rows"]) == len(CASES)
    for a, b in zip(haswell["rows"], prescott["rows"]):
        assert a == b, f"{a['arm']} scenario {a['scenario']} {a['system']} {a['method']}"
