"""Robustness: the unknown system as a real plant (noisy sensor, slightly wrong model).

For each arm, each cell (sensor noise sigma, model error) and each Jacobian source, the
configured methods solve seeded random targets.  The plant is the "true" arm
(:func:`models.perturbed_arm` of the nominal URDF, drawn with ``model_seed``); targets are its
FK of configurations drawn uniformly within the joint limits; limits are enforced.
Success and final accuracy are judged without noise on the true arm:
||r_d - g_true(q_final)|| < ``accuracy_m``.

Jacobian sources (``jacobian`` column):

- ``fd-paper``: forward differences with the paper's probe (``[unknown] probe``, 1e-6 rad);
- ``fd-1e-3``: forward differences, probe 1e-3 rad;
- ``fd-forward-opt``: forward differences at d = 2 sqrt(sigma / M), the minimiser of the
  column error bound M d / 2 + 2 sigma / d;
- ``fd-central-opt``: central differences at d = (3 sigma / M)^(1/3), the minimiser of
  M d^2 / 6 + sigma / d;
- ``broyden``: forward differences at d = 2 sqrt(sigma / M) once, then secant updates;
- ``nominal``: the nominal model's analytic Jacobian at the current q.

M is a bound on |d^2 g / dq_i^2| (and, used for the central bound, on the third derivative):
for a revolute joint alone, g(q + t e_i) turns on a circle about the joint axis, so every
derivative in t has norm rho_i, the end point's distance from that axis.  M is measured on
the nominal model as the largest ||(g(q + h e_i) - 2 g(q) + g(q - h e_i)) / h^2|| over the
target configurations and joints (h = 1e-3 rad; for a plain serial arm this is max rho_i,
and it also covers the paper arm's mimic couplings).  With sigma = 0 the rounding error of
g (1e-15 m) stands for sigma.

Stop rule under noise: tol = ``tol_fraction * accuracy_m`` and readings near the target are
averaged over the smallest ``repeats`` the noise floor allows (``tol >= 2 sigma /
sqrt(repeats)``, see :class:`methods.system.PlantSystem`); every reading is counted.
``tol_fraction`` and the averaging band were chosen on the tuning split (``tuning_seed``);
everything reported here is on the evaluation split (``seed``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import methods
from methods import linalg
import models
from methods.system import NOISE_FLOOR_K

from .config import ConfigError
from .index import IndexContext, register_section
from .report import markdown_table, write_table
from .style import style
from .sweep import MethodSpec

#: one marker per Jacobian source (the method's colour comes from study.style)
SOURCE_MARKERS = {"fd-paper": "v", "fd-1e-3": "^", "fd-forward-opt": "s", "fd-central-opt": "D",
                  "broyden": "P", "nominal": "o"}
ROUNDING_M = 1e-15       # stands for sigma when sigma = 0 (rounding error of g)
CURVATURE_STEP = 1e-3    # h of the second difference that measures M [rad]
SUMMARY_COLUMNS = [
    "arm", "system", "jacobian", "method", "noise_m", "model_error", "length_sigma_m",
    "offset_sigma_deg", "model_error_fk_m", "curvature_bound_m", "probe_rad", "scheme", "tol_m",
    "repeats", "targets", "success_rate", "observations_median", "observations_vs_exact",
    "jacobian_updates_median", "secant_updates_median", "joint_updates_median",
    "final_error_true_median_m", "final_error_true_p95_m",
]


@dataclass(frozen=True)
class Spec:
    """The ``[robustness]`` section of the config."""

    arms: tuple[str, ...]
    targets: int
    seed: int
    tuning_seed: int
    model_seed: int
    noise_m: tuple[float, ...]
    model_errors: tuple[tuple[float, float], ...]   # (length_sigma [m], offset_sigma [deg])
    goal_noise_m: float
    goal_model_error: tuple[float, float]
    accuracy_m: float
    tol_fraction: float
    max_iter: int
    attempts: int
    methods: tuple[str, ...]
    goal_methods: tuple[str, ...]
    goal_arms: tuple[str, ...]
    paper_break_noise_m: tuple[float, ...]
    paper_probe: float

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> "Spec":
        r = cfg["robustness"]
        errs = tuple((float(a) * 1e-3, float(b)) for a, b in r["model_errors_mm_deg"])
        goal = tuple(float(x) for x in r["goal_model_error_mm_deg"])
        spec = cls(
            tuple(r["arms"]), int(r["targets"]), int(r["seed"]), int(r["tuning_seed"]),
            int(r["model_seed"]), tuple(float(x) * 1e-3 for x in r["noise_mm"]), errs,
            float(r["goal_noise_mm"]) * 1e-3, (goal[0] * 1e-3, goal[1]), float(r["accuracy_m"]),
            float(r["tol_fraction"]), int(r["max_iter"]), int(r["attempts"]),
            tuple(r["methods"]), tuple(r["goal_methods"]), tuple(r["goal_arms"]),
            tuple(float(x) for x in r["paper_break_noise_m"]),
            float(cfg["unknown"]["probe"]),
        )
        if spec.seed == spec.tuning_seed:
            raise ConfigError("robustness: seed (evaluation) and tuning_seed must differ")
        if not spec.methods:
            raise ConfigError("robustness: methods must name at least one method")
        for m in spec.methods + spec.goal_methods:
            MethodSpec.parse(m).make()   # fail early on a bad method name or parameter
        return spec

    def cells(self) -> list[tuple[float, tuple[float, float]]]:
        """(sigma, model error): the noise line at the goal's model error, the model-error
        line at the goal's noise, the exact plant, and the paper scheme's break line."""
        cells = [(0.0, (0.0, 0.0))]
        cells += [(s, self.goal_model_error) for s in self.noise_m]
        cells += [(self.goal_noise_m, e) for e in self.model_errors]
        return list(dict.fromkeys(cells))


def draw_scenarios(arm: models.Arm, count: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(start, target configuration) pairs, both uniform within the joint limits, target i
    from ``default_rng([seed, 0, i])``, start i from ``default_rng([seed, 1, i, 0])`` (the
    sweep's rule; one place to switch to the scenario suite)."""
    return [(arm.random_configuration(np.random.default_rng([seed, 1, i, 0])),
             arm.random_configuration(np.random.default_rng([seed, 0, i]))) for i in range(count)]


def restart_configuration(arm: models.Arm, seed: int, i: int, attempt: int) -> np.ndarray:
    return arm.random_configuration(np.random.default_rng([seed, 1, i, attempt]))


def curvature_bound(arm: models.Arm, configs: list[np.ndarray]) -> float:
    """M [m/rad^2]: the largest ||d^2 g / dq_i^2|| over ``configs`` and joints (second
    differences of the nominal model's FK, step CURVATURE_STEP)."""
    h, M = CURVATURE_STEP, 0.0
    for q in configs:
        g0 = arm.fk(q)
        for i in range(arm.dof):
            e = np.zeros(arm.dof)
            e[i] = h
            M = max(M, linalg.norm(arm.fk(q + e) - 2 * g0 + arm.fk(q - e)) / h ** 2)
    return M


def optimal_probes(sigma: float, M: float) -> tuple[float, float]:
    """(forward, central) probes minimising the column error bounds (module docstring)."""
    s = max(sigma, ROUNDING_M)
    return 2.0 * math.sqrt(s / M), (3.0 * s / M) ** (1.0 / 3.0)


def jacobian_sources(sigma: float, M: float, paper_probe: float) -> list[tuple[str, str, dict]]:
    """(label, system kind, system parameters) of every Jacobian source at noise sigma."""
    d_f, d_c = optimal_probes(sigma, M)
    return [
        ("fd-paper", "unknown", {"probe": paper_probe, "scheme": "forward"}),
        ("fd-1e-3", "unknown", {"probe": 1e-3, "scheme": "forward"}),
        ("fd-forward-opt", "unknown", {"probe": d_f, "scheme": "forward"}),
        ("fd-central-opt", "unknown", {"probe": d_c, "scheme": "central"}),
        ("broyden", "broyden", {"probe": d_f, "scheme": "forward"}),
        ("nominal", "nominal", {}),
    ]


def stop_rule(sigma: float, spec: Spec) -> tuple[float, int]:
    """(tol, repeats): tol = tol_fraction * accuracy and the smallest repeats with
    tol >= NOISE_FLOOR_K sigma / sqrt(repeats)."""
    tol = spec.tol_fraction * spec.accuracy_m
    return tol, max(1, math.ceil((NOISE_FLOOR_K * sigma / tol) ** 2 * (1 - 1e-12)))


def _true_arm(nominal: models.Arm, name: str, error: tuple[float, float], seed: int) -> models.Arm:
    if error == (0.0, 0.0):
        return nominal
    return models.perturbed_arm(name, error[0], math.radians(error[1]), seed=seed)


def _solve_target(method: Any, make_system, nominal: models.Arm, true: models.Arm,
                  q0: np.ndarray, target: np.ndarray, i: int, spec: Spec, tol: float) -> dict:
    system = make_system(i)
    q, tot = q0, methods.Counts()
    t0 = time.perf_counter()
    for attempt in range(spec.attempts):
        problem = methods.Problem(q, target, tol=tol, max_iter=spec.max_iter, enforce_limits=True)
        res = method.solve(problem, system)
        for k, v in res.counts.as_dict().items():
            setattr(tot, k, getattr(tot, k) + v)
        if res.converged:
            break
        q = restart_configuration(nominal, spec.seed, i, attempt + 1)
    err = linalg.norm(true.fk(res.q) - target)
    ok = err < spec.accuracy_m and true.within_limits(res.q)
    return {"target": i, "status": str(res.status), "attempts": attempt + 1, "success": ok,
            "final_error_true_m": err, **tot.as_dict(), "wall_time_s": time.perf_counter() - t0}


def run_rows(spec: Spec, log=print) -> pd.DataFrame:
    """One row per (arm, cell, Jacobian source, method, target)."""
    rows = []
    for name in spec.arms:
        nominal = models.load_arm(name)
        scen = draw_scenarios(nominal, spec.targets, spec.seed)
        M = curvature_bound(nominal, [qt for _, qt in scen])
        cells = spec.cells() + [(s, spec.goal_model_error) for s in spec.paper_break_noise_m]
        goal_cells = {(0.0, (0.0, 0.0)), (spec.goal_noise_m, spec.goal_model_error)}
        for c, (sigma, error) in enumerate(cells):
            only_paper = c >= len(spec.cells())
            cell_methods = [m for m in spec.methods + spec.goal_methods
                            if m in spec.methods
                            or ((sigma, error) in goal_cells and name in spec.goal_arms)]
            true = _true_arm(nominal, name, error, spec.model_seed)
            targets = [true.fk(qt) for _, qt in scen]
            fk_err = float(np.median([linalg.norm(true.fk(qt) - nominal.fk(qt)) for _, qt in scen]))
            tol, repeats = stop_rule(sigma, spec)
            for label, kind, params in jacobian_sources(sigma, M, spec.paper_probe):
                if only_paper and label != "fd-paper":
                    continue

                def make_system(i, kind=kind, params=params):
                    kw = dict(params, noise=sigma, seed=[spec.seed, 2, i], repeats=repeats)
                    model = {"model": nominal} if kind == "nominal" else {}
                    return methods.make_system(true, kind, **model, **kw)

                for mlabel in cell_methods:
                    mspec = MethodSpec.parse(mlabel)
                    if only_paper and mlabel != spec.methods[0]:
                        continue
                    if kind not in methods.entry(mspec.name).systems and kind != "nominal":
                        continue
                    method = mspec.make()
                    for i, (q0, _) in enumerate(scen):
                        row = _solve_target(method, make_system, nominal, true, q0, targets[i], i,
                                            spec, tol)
                        rows.append({
                            "arm": name, "system": kind, "jacobian": label, "method": mlabel,
                            "noise_m": sigma, "length_sigma_m": error[0],
                            "offset_sigma_deg": error[1],
                            "model_error": f"{error[0] * 1e3:g} mm / {error[1]:g} deg",
                            "model_error_fk_m": fk_err, "probe_rad": params.get("probe", np.nan),
                            "scheme": params.get("scheme", ""), "tol_m": tol, "repeats": repeats,
                            "curvature_bound_m": M, "paper_break_line": only_paper, **row,
                        })
    return pd.DataFrame(rows)


def summarize(rows: pd.DataFrame) -> pd.DataFrame:
    """The summary per (arm, system, Jacobian source, method, noise, model error), from the rows."""
    keys = ["arm", "system", "jacobian", "method", "noise_m", "model_error", "length_sigma_m",
            "offset_sigma_deg", "model_error_fk_m", "curvature_bound_m", "probe_rad", "scheme",
            "tol_m", "repeats"]
    g = rows.groupby(keys, sort=False, dropna=False)
    out = g.agg(targets=("target", "size"), success_rate=("success", "mean"),
                observations_median=("observations", "median"),
                jacobian_updates_median=("jacobian_updates", "median"),
                secant_updates_median=("secant_updates", "median"),
                joint_updates_median=("joint_updates", "median"),
                final_error_true_median_m=("final_error_true_m", "median"),
                final_error_true_p95_m=("final_error_true_m", lambda x: float(np.percentile(x, 95))),
                ).reset_index()
    exact = out[(out.noise_m == 0) & (out.length_sigma_m == 0) & (out.offset_sigma_deg == 0)]
    ref = {(r.arm, r.jacobian, r.method): r.observations_median for r in exact.itertuples()}
    out["observations_vs_exact"] = [
        r.observations_median / ref[k] if (k := (r.arm, r.jacobian, r.method)) in ref else np.nan
        for r in out.itertuples()]
    return out[SUMMARY_COLUMNS]


def accuracy_figure(summary: pd.DataFrame, spec: Spec, path: Path) -> Path:
    """Median true error against median observations, one panel per (arm, noise level), at
    the goal's model error; one marker per (method, Jacobian source)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = summary[(summary.length_sigma_m == spec.goal_model_error[0])
                & (summary.offset_sigma_deg == spec.goal_model_error[1])
                & summary.noise_m.isin(spec.noise_m)]
    arms, noises = list(spec.arms), sorted(spec.noise_m)
    fig, axes = plt.subplots(len(arms), len(noises), figsize=(3.6 * len(noises), 3.3 * len(arms)),
                             squeeze=False, sharex=True, sharey=True)
    for a, arm in enumerate(arms):
        for n, sigma in enumerate(noises):
            ax = axes[a][n]
            for r in s[(s.arm == arm) & (s.noise_m == sigma)].itertuples():
                ax.scatter(r.observations_median, max(r.final_error_true_median_m, 1e-9),
                           color=style(r.method)["color"],
                           marker=SOURCE_MARKERS.get(r.jacobian, "x"), s=40,
                           alpha=1.0 if r.success_rate >= 0.95 else 0.35,
                           label=f"{r.method} / {r.jacobian}")
            ax.axhline(spec.accuracy_m, color="0.5", lw=0.8, ls="--")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{arm}, sigma = {sigma * 1e3:g} mm", fontsize=9)
            if a == len(arms) - 1:
                ax.set_xlabel("observations, median per target [count]")
            if n == 0:
                ax.set_ylabel("true final error, median [m]")
    legend: dict[str, Any] = {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(lab, h)
    if legend:
        fig.legend(list(legend.values()), list(legend), loc="lower center", ncol=4, fontsize=7,
                   frameon=False)
    e = spec.goal_model_error
    fig.suptitle(f"Accuracy against observations, model error {e[0] * 1e3:g} mm / {e[1]:g} deg "
                 f"(faded: success < 95 %; dashed: {spec.accuracy_m * 1e3:g} mm)", fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 0.95))
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


def _mm(x: float) -> str:
    return f"{x * 1e3:g} mm"


def verdict(summary: pd.DataFrame, spec: Spec) -> str:
    """A short verdict computed from the summary."""
    lines = []
    s = summary
    goal_e = spec.goal_model_error
    at_goal_err = (s.length_sigma_m == goal_e[0]) & (s.offset_sigma_deg == goal_e[1])
    for arm in spec.arms:
        a = s[s.arm == arm]
        g = a[at_goal_err[a.index] & (a.noise_m == spec.goal_noise_m)]
        ok = g[(g.success_rate >= 0.95) & (g.observations_vs_exact <= 2.0)].sort_values(
            "observations_median")
        head = (f"- **{arm}**, sigma = {_mm(spec.goal_noise_m)}, model error "
                f"{_mm(goal_e[0])} / {goal_e[1]:g} deg")
        if len(ok):
            b = ok.iloc[0]
            lines.append(f"{head}: goal met by `{b.method}` on `{b.jacobian}`: "
                         f"{b.success_rate:.0%} within {_mm(spec.accuracy_m)} (true error median "
                         f"{b.final_error_true_median_m * 1e3:.2f} mm), median "
                         f"{b.observations_median:g} observations = {b.observations_vs_exact:.2f}x "
                         f"the exact plant's ({len(ok)} of {len(g)} combinations meet it).")
        elif len(g):
            b = g.sort_values(["success_rate", "observations_median"], ascending=[False, True]).iloc[0]
            lines.append(f"{head}: goal NOT met; best `{b.method}` on `{b.jacobian}`: "
                         f"{b.success_rate:.0%}, {b.observations_vs_exact:.2f}x the exact plant's "
                         "observations.")
        paper = a[at_goal_err[a.index] & (a.jacobian == "fd-paper") & (a.method == spec.methods[0])]
        paper = paper.sort_values("noise_m")
        if len(paper):
            s0 = paper.success_rate.iloc[0]
            broken = paper[paper.success_rate < 0.5 * s0]
            fine = paper[(paper.success_rate >= 0.9 * s0) & (paper.noise_m > 0)]
            last = f"{fine.noise_m.max():.3g} m" if len(fine) else "none"
            where = (f"its success falls below half its exact-plant success ({s0:.0%}) at sigma = "
                     f"{broken.noise_m.iloc[0]:.3g} m (largest sigma keeping 90 % of it: {last})"
                     if len(broken) else "it keeps at least half its exact-plant success on this grid")
            parts = ", ".join(f"{r.noise_m:.3g} m: {r.success_rate:.0%}" for r in paper.itertuples())
            d = spec.paper_probe
            lines.append(f"  The paper's scheme (`{spec.methods[0]}`, forward differences, probe "
                         f"{d:g} rad): {where}; the probe turns sigma into a Jacobian error of "
                         f"about 2 sigma / d = {2 / d:.3g} sigma per entry.  Success by sigma: "
                         f"{parts}.")
        for sigma in sorted(x for x in spec.noise_m if x > 0):
            c = a[at_goal_err[a.index] & (a.noise_m == sigma)]
            p = c[(c.jacobian == "fd-paper") & (c.method == spec.methods[0])]
            alt = c[c.jacobian != "fd-paper"].sort_values(
                ["success_rate", "observations_median"], ascending=[False, True])
            if len(p) and len(alt):
                p, b = p.iloc[0], alt.iloc[0]
                lines.append(f"  At sigma = {_mm(sigma)}: paper scheme {p.success_rate:.0%} "
                             f"(median {p.observations_median:g} observations), best alternative "
                             f"`{b.method}` on `{b.jacobian}` {b.success_rate:.0%} (+"
                             f"{(b.success_rate - p.success_rate) * 100:.0f} points) with "
                             f"{b.observations_median:g} "
                             f"({p.observations_median / b.observations_median:.1f}x fewer).")
    return "\n".join(lines) + "\n"


def section(summary: pd.DataFrame, spec: Spec, rel: str = "robustness") -> str:
    """The index section: the verdict, the figure and a compact table at the goal point."""
    e = spec.goal_model_error
    goal = summary[(summary.noise_m == spec.goal_noise_m) & (summary.length_sigma_m == e[0])
                   & (summary.offset_sigma_deg == e[1])]
    cols = ["arm", "method", "jacobian", "success_rate", "observations_median",
            "observations_vs_exact", "final_error_true_median_m"]
    return "\n".join([
        "## Robustness: noisy sensor, slightly wrong model\n",
        f"{spec.targets} targets per arm (evaluation seed {spec.seed}; stop-rule constants chosen "
        f"on tuning seed {spec.tuning_seed}), success = true noise-free error < "
        f"{_mm(spec.accuracy_m)}, stop threshold {spec.tol_fraction:g} x that with readings near "
        f"the target averaged (each counted), up to {spec.attempts} attempts of "
        f"{spec.max_iter} joint updates, joint limits enforced.  The true arm is the nominal "
        f"URDF with seeded joint-origin displacements and joint-zero offsets (model seed "
        f"{spec.model_seed}).  `observations_vs_exact` divides by the same method and Jacobian "
        "source on the exact plant (sigma = 0, no model error).  Probes: d = 2 sqrt(sigma / M) "
        "(forward) and (3 sigma / M)^(1/3) (central) with M, the largest ||d^2 g / dq_i^2|| on "
        "the nominal model, = " + ", ".join(
            f"{m:.3g} m/rad^2 ({a})" for a, m in
            summary.groupby("arm", sort=False).curvature_bound_m.first().items()) + ".\n",
        verdict(summary, spec),
        f"![robustness]({rel}/accuracy_vs_observations.png)\n",
        f"At sigma = {_mm(spec.goal_noise_m)}, model error {_mm(e[0])} / {e[1]:g} deg:\n",
        markdown_table(goal[cols]),
        f"All cells: [{rel}/summary.md]({rel}/summary.md), rows: `{rel}/runs.csv`.\n",
    ])


def run_robustness(cfg: dict[str, Any], out: Path, log=print) -> dict[str, Any]:
    """Run the section and write ``out`` (runs.csv, summary.csv/md, the figure, verdict.md)."""
    spec = Spec.from_config(cfg)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_rows(spec, log)
    summary = summarize(rows)
    written = [out / "runs.csv"]
    rows.to_csv(written[0], index=False, float_format="%.10g")
    written += write_table(summary, out, "summary", "Robustness: every cell",
                           note=verdict(summary, spec))
    written.append(accuracy_figure(summary, spec, out / "accuracy_vs_observations.png"))
    return {"spec": spec, "rows": rows, "summary": summary, "written": written}


def stage(cfg: dict[str, Any], out: Path, tables: dict, written: list, timings: dict) -> None:
    """The study stage: run when ``[robustness] enabled``, results into ``tables``."""
    if not cfg["robustness"]["enabled"]:
        return
    t = time.perf_counter()
    res = run_robustness(cfg, out / "robustness")
    tables["robustness"] = res
    written += res["written"]
    timings["robustness"] = time.perf_counter() - t


def index_section(tables: dict[str, Any]) -> str:
    """The index's robustness section ('' when the stage did not run)."""
    res = tables.get("robustness")
    return section(res["summary"], res["spec"]) if res else ""


def _index_slot(ctx: IndexContext) -> str:
    return index_section(ctx.tables)


register_section("robustness", _index_slot)


def main(argv: list[str] | None = None) -> int:
    """``python -m study.robustness [--config FILE] [--out DIR]``: this section alone."""
    import argparse

    from .config import load_config

    p = argparse.ArgumentParser(prog="python -m study.robustness", description=main.__doc__)
    p.add_argument("--config", help="TOML file overriding study/default.toml")
    p.add_argument("--out", default="reports", help="output folder (writes OUT/robustness/)")
    args = p.parse_args(argv)
    try:
        cfg = load_config(args.config)
        t = time.perf_counter()
        res = run_robustness(cfg, Path(args.out) / "robustness")
    except (ConfigError, methods.MethodError, models.ModelError) as exc:
        print(f"error: {exc}")
        return 2
    print(verdict(res["summary"], res["spec"]))
    print(f"wrote {Path(args.out) / 'robustness'} in {time.perf_counter() - t:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
