"""Compare two methods on a random-target sweep of the Panda and plot the result.

    python examples/compare_on_sweep.py [OUT_DIR]     (default: example-out/compare_on_sweep)

Every method gets the same seeded targets and starts; success is judged by the study's own
forward kinematics (error < tol, q within the limits).  The plot shows, per method, the
fraction of targets solved within a budget of joint updates, in the colours every figure of
the study uses (``study.style.style``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from study.style import style  # noqa: E402
from study.sweep import run_sweep  # noqa: E402

METHODS = ["newton-const:h=1", "lm:w=0.1"]


def main(out: Path) -> int:
    rows = run_sweep("panda", "position", targets=15, seed=0, methods=METHODS, out=out,
                     restarts=5, max_iter=30, tol=1e-4, jobs=1)
    fig, ax = plt.subplots(figsize=(6, 4))
    budgets = np.arange(1, 181)
    for m in METHODS:
        g = rows[rows.method == m]
        solved = g.joint_updates[g.success].to_numpy()
        share = [100 * np.sum(solved <= b) / len(g) for b in budgets]
        st = style(m)
        ax.plot(budgets, share, color=st["color"], ls=st["linestyle"], label=m)
        print(f"{m:18s} solved {g.success.mean():6.1%}, median {np.median(g.joint_updates):g} "
              f"joint updates, median {1e3 * np.median(g.wall_time_s):.2f} ms per target")
    ax.set_xlabel("budget [joint updates per target, summed over restarts]")
    ax.set_ylabel("targets solved [%]")
    ax.set_ylim(0, 102)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = out / "comparison.png"
    fig.savefig(path, dpi=100)
    print(f"wrote {path}")
    return 0 if rows.success.mean() > 0.5 else 1


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1] if len(sys.argv) > 1 else "example-out/compare_on_sweep")))
