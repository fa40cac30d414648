"""Register a new IK method and run it in the study beside the paper's constant-h Newton.

    python examples/register_method.py [OUT_DIR]      (default: example-out/register_method)

The short route to a method: subclass ``methods.base.JacobianEveryStep`` (the loop that
computes f = r_d - g(q), tests the stop rule, takes a Jacobian at every iterate and counts
everything) and write only ``step``: the joint displacement dq from G = dg/dq and f.  The
registered name is all the study needs; it writes the usual tables and index.md.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import methods
from methods.base import JacobianEveryStep, pinv_step, positive
from study.config import load_config
from study.run import run_study


@methods.register("newton-clamped", description="pseudo-inverse Newton, step norm clamped")
@dataclass
class NewtonClamped(JacobianEveryStep):
    """dq = s G^+ f with s = min(1, dq_max / ||G^+ f||): a full Newton step, shortened to at
    most ``dq_max`` [rad] (2-norm) so that the end point stays near the straight line."""

    dq_max: float = 0.05

    def __post_init__(self) -> None:
        positive("dq_max", self.dq_max)   # a bad value is an error naming the parameter

    def step(self, state, problem, system, q, G, f):
        dq = pinv_step(G, f)              # G^T (G G^T)^-1 f; raises on a singular G G^T
        n = float(np.linalg.norm(dq))
        return dq if n <= self.dq_max else dq * (self.dq_max / n)


def main(out: Path) -> int:
    cfg = load_config(None)                          # the embedded default study config
    cfg["comparison"]["systems"] = ["known", "unknown"]
    cfg["suite"].update(arms=["paper"], evaluation=5)   # a small suite; the real-arm and
    cfg["robustness"]["enabled"] = False                # robustness stages are for the full study
    cfg["comparison"]["sweeps"] = {"newton-clamped": {"dq_max": [0.01, 0.05, 0.2]}}
    tables = run_study(cfg, out, only=["newton-clamped:dq_max=0.05", "newton-const:h=0.5"],
                       calibrate=False, arms=False, log=lambda *_: None)
    comp = tables["comparison"]
    cols = ["method", "system", "status", "joint_updates", "jacobian_updates", "observations",
            "max_path_deviation"]
    print(comp[cols].to_string(index=False))
    print(f"wrote {out / 'index.md'}")
    ours = comp[comp.method == "newton-clamped"]
    return 0 if len(ours) == 2 and (ours.status == "converged").all() else 1


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else "example-out/register_method")))
