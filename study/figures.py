"""Figures: the paper's Figures 4-7, convergence, calibration maps, comparison plots."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import methods  # noqa: E402
from models import Arm  # noqa: E402

DPI = 110


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def _equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(0), pts.max(0)
    c, half = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(c[2] - half, c[2] + half)


def orbit_figure(arm: Arm, res: methods.IKResult, target: np.ndarray, title: str,
                 path: Path, path_deviation: float) -> Path:
    """Left: 3D orbit of the end point, the straight start-target line, the arm at start and
    end.  Right: the orbit's distance from that line against progress along it."""
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    r = res.trace_r
    start, end = arm.skeleton(res.trace_q[0]), arm.skeleton(res.q)
    ax.plot(*start.T, "-o", color="0.6", lw=3, ms=4, label="arm at start")
    ax.plot(*end.T, "-o", color="k", lw=3, ms=4, label="arm at end")
    ax.plot(*np.array([r[0], target]).T, "--", color="tab:green", lw=1.2,
            label="straight line start-target")
    ax.plot(*r.T, color="tab:red", lw=1.5, label="orbit of the end point")
    ax.scatter(*target, color="tab:green", marker="*", s=120, label="target r_d")
    _equal_3d(ax, np.vstack([start, end, r, target]))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=7)
    c = res.counts
    ax.set_title(f"{c.joint_updates} joint / {c.jacobian_updates} Jacobian updates", fontsize=10)

    ax2 = fig.add_subplot(1, 2, 2)
    u = (target - r[0]) / np.linalg.norm(target - r[0])
    w = r - r[0]
    along = w @ u
    dist = np.linalg.norm(w - np.outer(along, u), axis=1)
    ax2.plot(along, dist * 1e3, color="tab:red", lw=1, label="end point at the iterates")
    renew = res.trace_renewed
    if 1 < renew.sum() < len(r) - 1:   # not when every step renews (constant h)
        ax2.plot(along[renew], dist[renew] * 1e3, ".", color="tab:blue", ms=3,
                 label="Jacobian renewed")
    ax2.axhline(path_deviation * 1e3, color="k", ls=":", lw=1,
                label=f"largest along the path: {path_deviation * 1e3:.2f} mm")
    ax2.set_xlabel("progress along the straight line [m]")
    ax2.set_ylabel("distance from the straight line [mm]")
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def convergence_figure(runs: dict[str, methods.IKResult], target: np.ndarray, tol: float,
                       path: Path) -> Path:
    """Error ||f|| and h against joint update, one line per run."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for label, res in runs.items():
        e = np.linalg.norm(target - res.trace_r, axis=1)
        label = label if res.converged else f"{label} ({res.status})"  # a run that ended badly
        ax1.semilogy(np.where(e > 0, e, np.nan), label=label)
        ax2.plot(np.arange(len(res.trace_h)), res.trace_h, label=label, lw=1)
    ax1.axhline(tol, color="k", ls=":", lw=1, label=f"stop threshold {tol} m")
    ax1.set_ylabel("||r_d - g(q_k)|| [m]")
    ax1.legend(fontsize=8)
    ax2.set_ylabel("h used for step k")
    ax2.set_xlabel("joint update k")
    if any(np.any(np.asarray(r.trace_h) > 0) for r in runs.values()):  # none: e.g. no step taken
        ax2.set_yscale("log")
    return _save(fig, path)


def calibration_figure(grid: pd.DataFrame, chosen: tuple[float, float],
                       paper: tuple[int, int], path: Path) -> Path:
    """Maps of joint and Jacobian updates over (h_increment, orbit_tol), 2 % cells marked."""
    incs = np.sort(grid.h_increment.unique())
    tols = np.sort(grid.orbit_tol_m.unique())
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, col, ref in zip(axes, ("joint_updates", "jacobian_updates"), paper):
        z = grid.pivot(index="h_increment", columns="orbit_tol_m", values=col)
        z = z.loc[incs, tols].to_numpy(float)
        half = (tols[1] - tols[0]) / 2 if len(tols) > 1 else 1e-4  # cells centred on values
        im = ax.imshow((z - ref) / ref * 100, origin="lower", aspect="auto", cmap="RdBu_r",
                       vmin=-60, vmax=60, extent=(tols[0] - half, tols[-1] + half, 0, len(incs)))
        ok = grid[grid.within_2pct]
        ax.plot(ok.orbit_tol_m, [np.searchsorted(incs, v) + 0.5 for v in ok.h_increment],
                "k.", ms=6, label="both counts within 2 % of the paper")
        ax.plot(chosen[1], np.searchsorted(incs, chosen[0]) + 0.5, "y*", ms=14,
                mec="k", label="default")
        ax.set_yticks(np.arange(len(incs)) + 0.5, [f"{v:g}" for v in incs])
        ax.set_xlabel("orbit_tol [m]")
        ax.set_title(f"{col.replace('_', ' ')}: % from paper's {ref}")
        fig.colorbar(im, ax=ax, label="% difference")
    axes[0].set_ylabel("h_increment")
    axes[0].legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def comparison_orbits_figure(arm: Arm, results: Iterable[methods.IKResult],
                             target: np.ndarray, path: Path) -> Path:
    """All methods' orbits (known system) over the straight line."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    pts = [target]
    first = None
    for res in results:
        ax.plot(*res.trace_r.T, lw=1.2, marker="." if len(res.trace_r) < 80 else None,
                label=f"{res.method} ({res.counts.joint_updates}/{res.counts.jacobian_updates})")
        pts.append(res.trace_r)
        first = res.trace_r[0]
    if first is not None:
        ax.plot(*np.array([first, target]).T, "k--", lw=1, label="straight line")
    ax.scatter(*target, color="k", marker="*", s=100)
    _equal_3d(ax, np.vstack(pts))
    ax.set_title("orbits on the known system (joint / Jacobian updates)", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    return _save(fig, path)


def pareto_figure(sweep: pd.DataFrame, path: Path) -> Path:
    """Jacobian and joint updates against the largest path deviation, per method sweep."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharex=True)
    for ax, col in zip(axes, ("jacobian_updates", "joint_updates")):
        for method, s in sweep[sweep.status == "converged"].groupby("method"):
            s = s.sort_values("max_path_deviation")
            ax.loglog(s.max_path_deviation * 1e3, s[col], "-o", ms=4, label=method)
        ax.set_xlabel("largest path deviation from the straight line [mm]")
        ax.set_ylabel(col.replace("_", " "))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("each method swept over its own parameter (known system, converged runs)")
    return _save(fig, path)
