"""Compute the tracking section: every (arm, path, formulation, system) run, the goals table,
the figures.  Seeded; writes tables (CSV + Markdown) and PNG figures into ``out`` only."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import methods
import models
from methods import track as T
from methods.track.pink_track import track_pink
from models.perturbed import perturbed_arm
from study.progress import Progress
from study.report import MANIFEST, remove_previous_outputs, write_table

#: the goals (numbers of the section's verdicts)
KERNEL_MEDIAN_US, KERNEL_P99_US = 5.0, 20.0
NOMINAL_RMS_MM, UNKNOWN_RMS_MM = 2.0, 5.0
VIOLATIONS = ["viol_position", "viol_velocity", "viol_acceleration"]


@dataclass
class Config:
    """What the section runs (a TOML file may set any field)."""

    arms: list[str] = field(default_factory=lambda: ["panda", "xarm7", "ur5", "kinova"])
    paths: list[str] = field(default_factory=lambda: ["line", "circle", "figure-eight", "pose"])
    methods: list[str] = field(default_factory=lambda: ["kernel", "pinv", "dls", "qp", "lookahead",
                                                        "corridor", "mpc"])
    pink: bool = True
    dt: float = 1e-3
    a_max: float = 20.0          # rad/s^2, every joint; v_max: the URDF's
    speed: float = 0.25          # m/s, peak
    seed: int = 1
    #: the closed loop (panda, circle): sigma [m], model error [m, deg], feedback gain
    loop_arm: str = "panda"
    loop_methods: list[str] = field(default_factory=lambda: ["kernel", "qp"])
    loop_systems: list[str] = field(default_factory=lambda: ["nominal", "unknown", "broyden"])
    noise: float = 5e-4
    length_error: float = 1e-3
    angle_error_deg: float = 0.2
    gain: float = 0.1
    probe: float = 0.02
    refresh: int = 500

    @classmethod
    def load(cls, path: Path | None) -> "Config":
        if path is None:
            return cls()
        data = tomllib.loads(Path(path).read_text())
        names = {f.name for f in fields(cls)}
        bad = sorted(set(data) - names)
        if bad:
            raise ValueError(f"{path}: unknown key(s) {bad}; valid keys: {sorted(names)}")
        return cls(**data)


def _path(arm: models.Arm, name: str, cfg: Config) -> T.Path:
    gen = T.GENERATORS[name]
    return gen(arm, seed=cfg.seed) if name == "pose" else gen(arm, seed=cfg.seed, speed=cfg.speed)


def _row(res: T.TrackResult, arm: str, path: str, label: str, system: str) -> dict[str, Any]:
    row = {"arm": arm, "path": path, "method": label, "system": system}
    row.update(res.summary())
    return row


def compute(cfg: Config, out: Path, progress: bool = True) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    remove_previous_outputs(out)
    import importlib.util
    use_pink = cfg.pink and importlib.util.find_spec("pink") is not None   # the peers extra
    # mpc solves its plan with DAQP (the peers extra): left out without it
    labels = [m for m in cfg.methods if importlib.util.find_spec("daqp") is not None
              or T.make(m).name != "mpc"] + (["pink"] if use_pink else [])
    known_runs = len(cfg.arms) * len(cfg.paths) * len(labels)
    loop_runs = len(cfg.loop_methods) * len(cfg.loop_systems)
    prog = Progress("tracking", known_runs + loop_runs, unit="runs", enabled=progress)
    rows, keep = [], {}
    for arm_name in cfg.arms:
        arm = models.load_arm(arm_name)
        for pname in cfg.paths:
            path = _path(arm, pname, cfg)
            for label in labels:
                if label == "pink":
                    res = track_pink(arm, path, dt=cfg.dt, a_max=cfg.a_max)
                else:
                    res = methods.track(arm, path, dt=cfg.dt, a_max=cfg.a_max, method=label)
                rows.append(_row(res, arm_name, pname, label, "known"))
                if arm_name == cfg.arms[0]:
                    keep[(pname, label)] = res
                prog.step()
    nominal = models.load_arm(cfg.loop_arm)
    true = perturbed_arm(nominal, cfg.length_error, math.radians(cfg.angle_error_deg), seed=cfg.seed)
    path = T.circle(nominal, seed=cfg.seed, speed=cfg.speed)
    loops = {}
    for kind in cfg.loop_systems:
        for label in cfg.loop_methods:
            kw: dict[str, Any] = {"model": nominal} if kind == "nominal" else {"probe": cfg.probe}
            system = methods.make_system(true, kind, noise=cfg.noise, seed=cfg.seed, **kw)
            extra = {"refresh": cfg.refresh} if kind == "unknown" else {}
            res = methods.track(true, path, dt=cfg.dt, a_max=cfg.a_max, system=system,
                                method=f"{label}:gain={cfg.gain}", **extra)
            sysname = {"unknown": "unknown+kalman", "broyden": "broyden"}.get(kind, kind)
            rows.append(_row(res, cfg.loop_arm, "circle", label, f"{sysname} sigma={cfg.noise * 1e3:g}mm"))
            loops[(kind, label)] = res
            prog.step()
    prog.close()
    df = pd.DataFrame(rows)
    paths = write_table(df, out, "tracking", "Tracking runs",
                        note=(f"dt = {cfg.dt:g} s, a_max = {cfg.a_max:g} rad/s^2, v_max the URDF's; "
                              "errors in mm and deg (the true arm's end frame against the desired "
                              "path at every tick), violations as (tick, joint) pairs, tick time "
                              "the whole per-tick call timed from Python (us, under the machine's "
                              "load), accel_rms the RMS joint acceleration [rad/s^2]; n_* counts."))
    paths += write_table(goals(df, cfg), out, "goals", "Goals",
                         note="Each verdict is computed from tracking.csv.")
    paths += _figures(keep, loops, out, cfg)
    (out / MANIFEST).write_text("\n".join(p.name for p in paths) + "\n")
    return paths


def goals(df: pd.DataFrame, cfg: Config) -> pd.DataFrame:
    """One row per goal: what was measured, the bound, pass or fail."""
    known = df[df.system == "known"]
    out = []
    k = known[(known.arm == "panda") & (known.method == "kernel")]
    pk = known[(known.arm == "panda") & (known.method == "pink")]
    if len(k):
        med, p99 = float(k.tick_median_us.median()), float(k.tick_p99_us.max())
        pink_med = float(pk.tick_median_us.median()) if len(pk) else float("nan")
        out.append({"goal": "kernel tick on panda, median [us]", "measured": med,
                    "bound": KERNEL_MEDIAN_US, "pink": pink_med, "pass": med <= KERNEL_MEDIAN_US})
        out.append({"goal": "kernel tick on panda, p99 [us]", "measured": p99, "bound": KERNEL_P99_US,
                    "pink": float(pk.tick_p99_us.max()) if len(pk) else float("nan"),
                    "pass": p99 <= KERNEL_P99_US})
    if len(known[known.method == "pink"]):
        worst = -np.inf
        ok = True
        for (arm, path), g in known.groupby(["arm", "path"]):
            kk, pp = g[g.method == "kernel"], g[g.method == "pink"]
            if len(kk) and len(pp):
                ratio = float(kk.max_mm.iloc[0]) / max(float(pp.max_mm.iloc[0]), 1e-300)
                worst = max(worst, ratio)
                ok &= bool(kk.max_mm.iloc[0] <= pp.max_mm.iloc[0] and kk.rms_mm.iloc[0] <= pp.rms_mm.iloc[0])
        viol = int(known[known.method == "kernel"][VIOLATIONS].to_numpy().sum())
        out.append({"goal": "kernel max error / pink's, worst path", "measured": worst, "bound": 1.0,
                    "pink": 1.0, "pass": ok})
        out += _same_limits(known)
        out.append({"goal": "kernel limit violations, every path", "measured": viol, "bound": 0,
                    "pink": int(known[known.method == "pink"][VIOLATIONS].to_numpy().sum()),
                    "pass": viol == 0})
    loop = df[df.system != "known"]
    for prefix, bound in (("nominal", NOMINAL_RMS_MM), ("unknown+kalman", UNKNOWN_RMS_MM)):
        g = loop[loop.system.str.startswith(prefix) & (loop.method == "kernel")]
        if len(g):
            v = float(g.rms_mm.iloc[0])
            nviol = int(g[VIOLATIONS].to_numpy().sum())
            out.append({"goal": f"closed loop {prefix}, circle, RMS [mm]", "measured": v,
                        "bound": bound, "pink": float("nan"), "pass": v <= bound and nviol == 0})
    return pd.DataFrame(out)


def _same_limits(known: pd.DataFrame) -> list[dict[str, Any]]:
    """The comparison with pink at the same limits: the kernel against pink where pink keeps
    them; where pink exceeds them, our best run that keeps them (any formulation, 0 violations)
    against pink; and how often and how far pink exceeds them."""
    holds, breaks = [], []
    for (arm, path), g in known.groupby(["arm", "path"], sort=False):
        pp = g[g.method == "pink"]
        if len(pp):
            (breaks if int(pp[VIOLATIONS].to_numpy().sum()) else holds).append((arm, path, g, pp.iloc[0]))
    out: list[dict[str, Any]] = []
    if holds:
        worst, ok = -np.inf, True
        for _, _, g, p in holds:
            kk = g[g.method == "kernel"]
            if len(kk):
                k = kk.iloc[0]
                worst = max(worst, float(k.max_mm) / max(float(p.max_mm), 1e-300))
                ok &= bool(k.max_mm <= p.max_mm and k.rms_mm <= p.rms_mm and k[VIOLATIONS].sum() == 0)
        out.append({"goal": f"kernel max error / pink's, the {len(holds)} paths where pink keeps the limits",
                    "measured": worst, "bound": 1.0, "pink": 1.0, "pass": ok})
    if breaks:
        worst, ok, where = -np.inf, True, []
        for arm, path, g, p in breaks:
            mine = g[(g.method != "pink") & (g[VIOLATIONS].sum(axis=1) == 0)]
            if not len(mine):
                ok = False
                continue
            b = mine.loc[mine.max_mm.idxmin()]
            ratio = float(b.max_mm) / max(float(p.max_mm), 1e-300)
            worst = max(worst, ratio)
            ok &= bool(b.max_mm <= p.max_mm and b.rms_mm <= p.rms_mm)
            where.append(f"{arm} {path}: {b.method} {ratio:.3g}")
        goal = ("best max error within the limits / pink's, the paths where pink exceeds them ("
                + "; ".join(where) + ")")
        out.append({"goal": goal, "measured": worst, "bound": 1.0, "pink": 1.0, "pass": ok})
    pk = known[known.method == "pink"]
    if len(pk):
        nviol = int(pk[VIOLATIONS].to_numpy().sum())
        excess = float(pk.v_excess_pct.max()) if "v_excess_pct" in pk else float("nan")
        out.append({"goal": (f"pink limit violations, every path ((tick, joint) pairs; worst {excess:.2g} % "
                             "above v_max)"), "measured": nviol, "bound": 0, "pink": nviol,
                    "pass": nviol == 0})
    return out


def _equal(ax: Any, pts: np.ndarray) -> None:
    """Equal scales on the three axes (a cube around the points [mm])."""
    pts = pts[np.isfinite(pts).all(axis=1)]
    c = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    h = 0.5 * float(np.max(pts.max(axis=0) - pts.min(axis=0))) or 1.0
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)


def _figures(keep: dict, loops: dict, out: Path, cfg: Config) -> list[Path]:
    paths = []
    names = sorted({p for p, _ in keep}, key=cfg.paths.index)
    if names:
        fig = plt.figure(figsize=(4.2 * len(names), 4.2))
        for i, pname in enumerate(names):
            ax = fig.add_subplot(1, len(names), i + 1, projection="3d")
            ref = next(r for (p, _), r in keep.items() if p == pname)
            ax.plot(*(1e3 * ref.desired.T), "k--", lw=1.5, label="desired")
            for (p, label), r in keep.items():
                if p == pname and label in ("kernel", "pink"):
                    ax.plot(*(1e3 * r.position.T), lw=1, label=f"followed, {label}")
            _equal(ax, 1e3 * ref.desired)
            ax.set_title(f"{cfg.arms[0]}: {pname}")
            ax.set_xlabel("x [mm]")
            ax.set_ylabel("y [mm]")
            ax.set_zlabel("z [mm]")
            ax.legend(fontsize=7, loc="upper left")
        fig.tight_layout()
        paths.append(out / "paths_3d.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
        fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.4), squeeze=False)
        for ax, pname in zip(axes[0], names):
            for (p, label), r in keep.items():
                if p == pname:
                    ax.semilogy(r.t, np.maximum(r.error, 1e-16) * 1e3, lw=1, label=label)
            ax.set_title(f"{cfg.arms[0]}: {pname}")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("position error [mm]")
            ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / "error_known.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    if loops:
        fig = plt.figure(figsize=(11, 4.2))
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        ref = next(iter(loops.values()))
        ax.plot(*(1e3 * ref.desired.T), "k--", lw=1.5, label="desired")
        for (kind, label), r in loops.items():
            if label == "kernel":
                ax.plot(*(1e3 * r.position.T), lw=0.8, label=f"followed, {kind}")
        _equal(ax, 1e3 * ref.desired)
        ax.set_xlabel("x [mm]")
        ax.set_ylabel("y [mm]")
        ax.set_zlabel("z [mm]")
        ax.set_title(f"closed loop, {cfg.loop_arm} circle, sigma = {cfg.noise * 1e3:g} mm")
        ax.legend(fontsize=7, loc="upper left")
        ax2 = fig.add_subplot(1, 2, 2)
        for (kind, label), r in loops.items():
            ax2.semilogy(r.t, np.maximum(r.error, 1e-9) * 1e3, lw=0.8, label=f"{kind}, {label}")
        ax2.set_xlabel("t [s]")
        ax2.set_ylabel("position error [mm]")
        ax2.set_title("closed-loop error")
        ax2.legend(fontsize=7)
        fig.tight_layout()
        paths.append(out / "closed_loop.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths
