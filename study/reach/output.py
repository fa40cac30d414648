"""Writing a :class:`study.reach.compute.ReachMap` to ``OUT``: the grid, tables, figures.

- ``grid.csv``: one row per voxel within reach: integer indices ``i, j, k``, centre ``x, y,
  z`` [m], ``reachable`` (0/1), ``evidence`` (``sampling``, ``ik`` or empty),
  ``manipulability`` (Yoshikawa w, the 6 x n Jacobian's sqrt(det(J J^T)), at the stored q),
  ``orientations`` (how many of the K sampled orientations were found),
  ``orientation_fraction`` and the stored configuration ``q0 .. q{n-1}`` [rad or m] (every
  float with 17 significant digits, so the q read back is the q stored);
- ``counts.csv/.md``: how many voxels and pairs each stage settled, the recall check and the
  forward-kinematics re-check of the stored q's;
- ``settings.csv/.md``: the map's settings; ``run.csv/.md``: wall times of the stages and the
  executor (not part of the map: they change from run to run);
- ``slices.png``: three orthogonal slices through the arm's base (x-y, x-z, y-z planes), the
  orientation fraction in colour (one colour scale, units on the axes), unreachable voxels
  blank; ``slices_manipulability.png`` the same for w; ``view3d.png``: the reachable voxels
  in 3-D, coloured by orientation fraction.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from study.report import write_table  # noqa: E402

from .compute import ReachMap  # noqa: E402

EVIDENCE = {0: "", 1: "sampling", 2: "ik"}
GRID_CSV = "grid.csv"


def grid_frame(m: ReachMap) -> pd.DataFrame:
    g = m.grid
    ijk, xyz = g.ijk(), g.centres()
    n = m.q.shape[1]
    data = {"i": ijk[:, 0], "j": ijk[:, 1], "k": ijk[:, 2], "x": xyz[:, 0], "y": xyz[:, 1],
            "z": xyz[:, 2], "reachable": m.reachable.astype(int),
            "evidence": [EVIDENCE[int(e)] for e in m.evidence],
            "manipulability": m.manipulability, "orientations": m.orient_ok.sum(axis=1),
            "orientation_fraction": m.fraction}
    for c in range(n):
        data[f"q{c}"] = m.q[:, c]
    return pd.DataFrame(data)


def counts_frame(m: ReachMap, check: tuple[int, int], check_samples: int) -> pd.DataFrame:
    K = m.cfg.orientations
    reach = m.reachable
    rows = [
        ("voxels in the grid", m.grid.side ** 3),
        ("voxels beyond reach (skipped)", m.grid.side ** 3 - m.grid.size),
        ("voxels within reach", m.grid.size),
        ("position-reachable: hit by sampling", int((m.evidence == 1).sum())),
        ("position-reachable: found by IK", int((m.evidence == 2).sum())),
        ("position-reachable: total", int(reach.sum())),
        ("IK tried, not found", int((m.tried & ~reach).sum())),
        ("stored q re-checked by FK (Pinocchio)", m.verified),
        ("stored q refuted by FK (dropped)", m.dropped),
        ("orientation pairs (reachable voxels x K)", int(reach.sum()) * K),
        ("orientation pairs found: from sampling seeds", int((m.orient_stage == 3).sum())),
        ("orientation pairs found: by propagation", int((m.orient_stage == 4).sum())),
        ("orientation pairs found: total", int(m.orient_ok.sum())),
        ("found pairs re-checked by FK (Pinocchio; a sample)", m.pairs_checked),
        ("found pairs refuted by FK (dropped)", m.pairs_refuted),
        ("recall check: configurations drawn", check_samples),
        ("recall check: voxels hit", check[0]),
        ("recall check: hit and marked reachable", check[1]),
    ]
    df = pd.DataFrame(rows, columns=["count", "value"])
    return df


def _slice_planes(m: ReachMap, values: np.ndarray) -> list[tuple[str, str, str, np.ndarray,
                                                                  np.ndarray, np.ndarray]]:
    """The x-y, x-z and y-z planes through the base: (title, x label, y label, values 2-D,
    axis 1 coords, axis 2 coords)."""
    g = m.grid
    s, c, h = g.side, g.center, g.voxel
    full = np.full(s ** 3, np.nan)
    full[g.flat] = np.where(m.reachable, values, np.nan)
    cube = full.reshape(s, s, s)
    ax = [c[d] + h * (np.arange(s) - g.m) for d in range(3)]
    mid = g.m
    return [(f"x-y plane, z = {c[2]:.3f} m", "x [m]", "y [m]", cube[:, :, mid], ax[0], ax[1]),
            (f"x-z plane, y = {c[1]:.3f} m", "x [m]", "z [m]", cube[:, mid, :], ax[0], ax[2]),
            (f"y-z plane, x = {c[0]:.3f} m", "y [m]", "z [m]", cube[mid, :, :], ax[1], ax[2])]


def slices_figure(m: ReachMap, values: np.ndarray, label: str, path: Path, vmin: float | None,
                  vmax: float | None) -> Path:
    planes = _slice_planes(m, values)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.8), constrained_layout=True)
    h = m.grid.voxel
    im = None
    for axis, (title, xl, yl, img, a, b) in zip(axes, planes):
        im = axis.imshow(img.T, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax,
                         extent=(a[0] - h / 2, a[-1] + h / 2, b[0] - h / 2, b[-1] + h / 2))
        axis.set_title(title)
        axis.set_xlabel(xl)
        axis.set_ylabel(yl)
        axis.set_aspect("equal")
    fig.colorbar(im, ax=list(axes), shrink=0.85, label=label)
    fig.suptitle(f"{m.cfg.arm}: {h * 100:g} cm voxels through the base (blank: no configuration "
                 "found there)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def view3d_figure(m: ReachMap, path: Path) -> Path:
    xyz = m.grid.centres()[m.reachable]
    frac = m.fraction[m.reachable]
    fig = plt.figure(figsize=(8, 7), constrained_layout=True)
    ax = fig.add_subplot(projection="3d")
    # the half with y <= base y, seen from +y, so that the inside shows
    keep = xyz[:, 1] <= m.grid.center[1] + 1e-12
    sc = ax.scatter(xyz[keep, 0], xyz[keep, 1], xyz[keep, 2], c=frac[keep], cmap="viridis", vmin=0,
                    vmax=1, s=max(2.0, 600 * m.grid.voxel ** 2), marker="s", depthshade=False)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=60)   # from +y: the cut face y = base y shows the inside
    fig.colorbar(sc, ax=ax, shrink=0.7, label="fraction of the sampled orientations reachable")
    ax.set_title(f"{m.cfg.arm}: reachable voxels (the half y <= {m.grid.center[1]:.3f} m)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write(m: ReachMap, out: Path, check: tuple[int, int], check_samples: int,
          figures: bool = True) -> list[Path]:
    """Write every file of the section into ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    grid = grid_frame(m)
    path = out / GRID_CSV
    tmp = out / f".{GRID_CSV}.tmp"
    grid.to_csv(tmp, index=False, float_format="%.17g")
    tmp.replace(path)
    written.append(path)
    written += write_table(counts_frame(m, check, check_samples), out, "counts",
                           f"Reachability map of {m.cfg.arm}: counts")
    settings = pd.DataFrame([{"setting": k, "value": str(v)} for k, v in m.cfg.settings().items()]
                            + [{"setting": "check_samples", "value": str(check_samples)}])
    written += write_table(settings, out, "settings", "Settings of the map")
    run = pd.DataFrame([{"stage": k.removesuffix("_s"), "wall_s": v, "cpu_s": m.cpu.get(k, float("nan"))}
                        for k, v in m.timings.items()]
                       + [{"stage": f"executor: {m.executor}", "wall_s": float("nan"),
                           "cpu_s": float("nan")}])
    written += write_table(run, out, "run", "Wall time of the run (changes from run to run)",
                           "cpu_s: CPU seconds of this process, every thread (Dask workers' not "
                           "included); wall_s depends on the machine's load.")
    if not figures:
        return written
    written.append(slices_figure(m, m.fraction, "fraction of the sampled orientations reachable",
                                 out / "slices.png", 0.0, 1.0))
    written.append(slices_figure(m, m.manipulability, "manipulability sqrt(det(J J^T)) "
                                 "[m^3] (6 x n J)", out / "slices_manipulability.png", 0.0, None))
    written.append(view3d_figure(m, out / "view3d.png"))
    return written
