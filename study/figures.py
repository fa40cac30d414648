"""Figures: the paper's Figures 4-7, convergence, calibration maps, comparison plots.

Every method line takes its colour and marker from :func:`study.style.style`, the same in
every figure; every axis is labelled with its unit; every legend entry has drawn data.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

import methods  # noqa: E402
from methods.path import segment_distances  # noqa: E402
from models import Arm  # noqa: E402

from .style import LINE, START, TARGET, style  # noqa: E402

DPI = 110
#: calibration maps: colour scale of the % difference from the paper, clipped beyond this
CAL_CLIP = 60.0
#: system kind -> line style of the paper runs (colour = method)
SYSTEM_DASH = {"known": "-", "unknown": (0, (5, 3)), "broyden": ":"}


def _save(fig: plt.Figure, path: Path, rect: tuple[float, float, float, float] | None = None
          ) -> Path:
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=DPI, metadata={"Software": None})
    plt.close(fig)
    return path


def _equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(0), pts.max(0)
    c, half = (lo + hi) / 2, max((hi - lo).max() / 2 * 1.05, 1e-3)
    ax.set_xlim(c[0] - half, c[0] + half)
    ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_zlim(c[2] - half, c[2] + half)


def _label_3d(ax) -> None:
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def line_deviation(r: np.ndarray, start: np.ndarray, target: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Progress s_k = (r_k - r_0) . u along the straight start-target line (u its unit
    direction, L its length) [m] and distance d_k = ||(r_k - r_0) - clip(s_k, 0, L) u|| from the
    closed start-target segment [m] (a point past the target is as far off as it ran past;
    s_k > L shows the overshoot)."""
    L = float(np.linalg.norm(target - start))
    u = (target - start) / L
    w = r - start
    along = w @ u
    return along, segment_distances(r, start, target)


#: two orbits closer than this everywhere [m] are drawn as one ("same as ..." in the legend)
SAME_ORBIT_M = 1e-6


def _same_trace(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=0, atol=SAME_ORBIT_M))


def orbit_figure(arm: Arm, res: methods.IKResult, target: np.ndarray, title: str,
                 path: Path, path_deviation: float, orbit_tol: float | None = None) -> Path:
    """Left: 3D orbit of the end point drawn over the straight start-target line (thin, so an
    orbit millimetres from it still shows), the arm at start and end; its title gives the
    largest distance.  Right: the orbit's distance from that line [mm] against progress
    along it [m]; with ``orbit_tol`` [m] (controllable h) the band |d| <= orbit_tol
    in which the held Jacobian is kept is shaded."""
    st = style(res.method)
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.computed_zorder = False          # draw in call order: the line stays on top
    r = res.trace_r
    start, end = arm.skeleton(res.trace_q[0]), arm.skeleton(res.q)
    ax.plot(*start.T, "-o", color="0.65", lw=3, ms=4, label="arm at start", zorder=1)
    ax.plot(*end.T, "-o", color="0.25", lw=3, ms=4, label="arm at end", zorder=1)
    ax.plot(*np.array([r[0], target]).T, label="straight line start-target", zorder=2,
            **{**LINE, "linewidth": 0.9})
    ax.plot(*r.T, color=st["color"], lw=2.6, alpha=0.8,
            label=f"orbit of the end point ({res.method})", zorder=3)
    ax.scatter(*r[0], label="start r_0", **START)
    ax.scatter(*target, label="target r_d", **TARGET)
    _equal_3d(ax, np.vstack([start, end, r, target]))
    _label_3d(ax)
    ax.legend(loc="upper left", fontsize=7)
    c = res.counts
    ax.set_title(f"{c.joint_updates} joint / {c.jacobian_updates} Jacobian updates; largest "
                 f"distance from the line {path_deviation * 1e3:.2f} mm (right)", fontsize=9)

    ax2 = fig.add_subplot(1, 2, 2)
    along, dist = line_deviation(r, r[0], target)
    if orbit_tol is not None:
        ax2.axhspan(0, orbit_tol * 1e3, color=st["color"], alpha=0.12, lw=0,
                    label=f"orbit_tol band: J kept while within {orbit_tol * 1e3:.2f} mm")
        ax2.axhline(orbit_tol * 1e3, color=st["color"], lw=0.8, alpha=0.6)
    ax2.plot(along, dist * 1e3, color=st["color"], lw=1, label="end point at the iterates")
    renew = res.trace_renewed
    if 1 < renew.sum() < len(r) - 1:   # not when every step renews (constant h)
        ax2.plot(along[renew], dist[renew] * 1e3, ".", color="k", ms=3,
                 label="Jacobian renewed")
    ax2.axhline(path_deviation * 1e3, color="k", ls=":", lw=1,
                label=f"largest along the path: {path_deviation * 1e3:.2f} mm")
    ax2.set_xlabel("progress along the straight line [m]")
    ax2.set_ylabel("distance from the start-target segment [mm]")
    ax2.set_ylim(bottom=0)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def convergence_figure(runs: dict[str, methods.IKResult], target: np.ndarray, tol: float,
                       path: Path) -> Path:
    """Error ||r_d - g(q_k)|| [m] and step coefficient h against joint update k, one line per
    run (colour = method, dash = system).  A run whose trace equals an earlier one exactly is
    drawn and labelled as such ("same as ...") instead of hiding under it."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    drawn: list[tuple[str, methods.IKResult]] = []
    for label, res in runs.items():
        twin = next((lab for lab, other in drawn if _same_trace(other.trace_r, res.trace_r)), None)
        drawn.append((label, res))
        st = style(res.method)
        dash = SYSTEM_DASH.get(res.system, "-")
        text = label + (f" (same as {twin} to 1 µm)" if twin else "")
        kw = dict(color=st["color"], ls=dash, lw=2.4 if twin is None else 1.2,
                  alpha=0.55 if twin is None else 1.0)
        e = np.linalg.norm(target - res.trace_r, axis=1)
        text = text if res.converged else f"{text} ({res.status})"  # a run that ended badly
        ax1.semilogy(np.where(e > 0, e, np.nan), label=text, **kw)
        ax2.plot(np.arange(len(res.trace_h)), res.trace_h, label=text, **kw)
    ax1.axhline(tol, color="k", ls=":", lw=1, label=f"stop threshold {tol:g} m")
    ax1.set_ylabel("error ||r_d - g(q_k)|| [m]")
    ax1.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))   # beside, never on a curve
    ax1.grid(alpha=0.3, which="both")
    ax2.set_ylabel("step coefficient h of step k [1]")
    ax2.set_xlabel("joint update k [1]")
    if any(np.any(np.asarray(r.trace_h) > 0) for r in runs.values()):  # none: e.g. no step taken
        ax2.set_yscale("log")
    ax2.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax2.grid(alpha=0.3, which="both")
    return _save(fig, path)


def calibration_figure(grid: pd.DataFrame, chosen: tuple[float, float],
                       paper: tuple[int, int], path: Path) -> Path:
    """Maps of joint and Jacobian updates over (h_increment, orbit_tol): the % difference
    from the paper's count, colour scale clipped at ±CAL_CLIP % (the colour bar's arrows and
    its label give the full range), cells within 2 % marked."""
    incs = np.sort(grid.h_increment.unique())
    tols = np.sort(grid.orbit_tol_m.unique())
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.6), sharey=True)
    for ax, col, ref in zip(axes, ("joint_updates", "jacobian_updates"), paper):
        z = grid.pivot(index="h_increment", columns="orbit_tol_m", values=col)
        pct = (z.loc[incs, tols].to_numpy(float) - ref) / ref * 100
        lo, hi = float(np.nanmin(pct)), float(np.nanmax(pct))
        half = (tols[1] - tols[0]) / 2 if len(tols) > 1 else 1e-4  # cells centred on values
        im = ax.imshow(pct, origin="lower", aspect="auto", cmap="RdBu_r", vmin=-CAL_CLIP,
                       vmax=CAL_CLIP, extent=(tols[0] - half, tols[-1] + half, 0, len(incs)))
        ok = grid[grid.within_2pct]
        if len(ok):
            ax.plot(ok.orbit_tol_m, [np.searchsorted(incs, v) + 0.5 for v in ok.h_increment],
                    "k.", ms=6, label="both counts within 2 % of the paper")
        ax.plot(chosen[1], np.searchsorted(incs, chosen[0]) + 0.5, "y*", ms=14,
                mec="k", label="default")
        ax.set_yticks(np.arange(len(incs)) + 0.5, [f"{v:g}" for v in incs])
        ax.set_xlabel("orbit_tol [m]")
        ax.set_title(f"{col.replace('_', ' ')}: % from the paper's {ref}", fontsize=10)
        clipped = lo < -CAL_CLIP or hi > CAL_CLIP
        extend = {(True, True): "both", (True, False): "min", (False, True): "max"}.get(
            (lo < -CAL_CLIP, hi > CAL_CLIP), "neither")
        fig.colorbar(im, ax=ax, extend=extend,
                     label=f"% difference (colour clipped at ±{CAL_CLIP:g} %; "
                           f"range {lo:+.0f} to {hi:+.0f} %)" if clipped
                     else f"% difference (range {lo:+.0f} to {hi:+.0f} %)")
    axes[0].set_ylabel("h_increment [1]")
    axes[0].legend(fontsize=7, loc="upper right")
    return _save(fig, path)


def comparison_orbits_figure(arm: Arm, results: Iterable[methods.IKResult],
                             target: np.ndarray, path: Path) -> Path:
    """Left: every method's orbit (one system) in 3D over the straight line.  Right: each
    orbit's distance from the start-target segment [mm, log scale] against progress along it [m],
    where millimetre differences between methods show.  Methods with exactly the same orbit
    as an earlier one say so in the legend."""
    results = list(results)
    fig = plt.figure(figsize=(13, 5.8))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    ax.computed_zorder = False
    ax2 = fig.add_subplot(1, 2, 2)
    pts = [target]
    start = results[0].trace_r[0] if results else None
    floor = 1e-2  # mm: the start point sits on the line; log axes need a floor
    drawn: list[methods.IKResult] = []
    for res in results:
        twin = next((o.method for o in drawn if _same_trace(o.trace_r, res.trace_r)), None)
        drawn.append(res)
        st = style(res.method)
        r = res.trace_r
        c = res.counts
        label = f"{res.method} ({c.joint_updates} / {c.jacobian_updates})" + (
            f", same orbit as {twin} to 1 µm" if twin else "")
        every = max(1, len(r) // 12)
        kw = dict(color=st["color"], marker=st["marker"], markevery=every, ms=5,
                  ls=st["linestyle"], lw=1.4 if twin is None else 1.0)
        ax.plot(*r.T, label=label, zorder=2, **kw)
        along, dist = line_deviation(r, r[0], target)
        ax2.plot(along, np.maximum(dist * 1e3, floor), label=label, **kw)
        pts.append(r)
    if start is not None:
        ax.plot(*np.array([start, target]).T, label="straight line start-target", zorder=3,
                **LINE)
        ax.scatter(*start, label="start r_0", **START)
    ax.scatter(*target, label="target r_d", **TARGET)
    _equal_3d(ax, np.vstack(pts))
    _label_3d(ax)
    ax.set_title("orbits of the end point (legend: joint / Jacobian updates)", fontsize=10)
    ax2.set_yscale("log")
    ax2.set_xlabel("progress along the straight line [m]")
    ax2.set_ylabel(f"distance from the start-target segment [mm] (log; floor {floor:g} mm)")
    ax2.set_title("deviation from the start-target segment, per method", fontsize=10)
    ax2.grid(alpha=0.3, which="both")
    handles, labels = ax.get_legend_handles_labels()   # one legend for both, below: on no trace
    ncol = 3
    fig.legend(handles, labels, loc="lower center", ncol=ncol, fontsize=7, frameon=False)
    kinds = sorted({r.system for r in results})
    fig.suptitle(f"every method on the paper's scenario, {', '.join(kinds)} system")
    rows = -(-len(labels) // ncol)
    return _save(fig, path, rect=(0, min(0.4, 0.035 * rows + 0.02), 1, 1))


def pareto_figure(sweep: pd.DataFrame, path: Path) -> Path:
    """Jacobian and joint updates against the largest path deviation, per method sweep.

    Points are not joined (a sweep's order is not a path); each is labelled with its
    parameter value, and the method's default value is ringed."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), sharex=True)
    conv = sweep[sweep.status == "converged"]
    for ax, col in zip(axes, ("jacobian_updates", "joint_updates")):
        ringed = False
        for method, s in conv.groupby("method"):
            st = style(method)
            param = s.parameter.iloc[0]
            x, y = s.max_path_deviation * 1e3, s[col]
            ax.scatter(x, y, color=st["color"], marker=st["marker"], s=30,
                       label=f"{method} ({param})")
            for xi, yi, v in zip(x, y, s.value):
                ax.annotate(f"{v:g}", (xi, yi), fontsize=6, xytext=(3, 3),
                            textcoords="offset points", color=st["color"])
            try:
                default = methods.parameters(method).get(param)
            except methods.MethodError:
                default = None
            d = s[np.isclose(s.value.astype(float), float(default))] if isinstance(
                default, (int, float)) else s.iloc[:0]
            if len(d):
                ax.scatter(d.max_path_deviation * 1e3, d[col], s=160, facecolors="none",
                           edgecolors=st["color"], lw=1.5,
                           label=None if ringed else "ring: the method's default value")
                ringed = True
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("largest path deviation from the start-target segment [mm]")
        ax.set_ylabel(col.replace("_", " ") + " [1]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("each method swept over its own parameter (known system, converged runs; "
                 "labels: parameter value)")
    return _save(fig, path)
