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

Budgets: every method gets ``attempts`` attempts of ``max_iter`` joint updates, unless
``[robustness.budgets]`` gives its family (the name before ``:``) its own ``{max_iter,
attempts}``: a method whose steps are short by design (``corridor-line`` moves a fraction of
the line per step and refines near the target) needs more updates per attempt than Newton-type
steps do; the budget is part of the row (``max_iter``, ``attempts_allowed``).

Intervals and verdicts: the success rate of a cell is k / n (k successes over n targets); its
95 % interval is Wilson's score interval (:func:`wilson_interval`), columns ``success_low`` and
``success_high``.  A verdict on a threshold is printed only where the interval lies on one
side of it: "met" needs the lower end >= the threshold, "not met" the upper end below it;
otherwise the cell is "undecided at n targets".  Where ``evidence`` names a committed larger
run of this section (same config but the number of targets), the index's verdicts read it.
"""

from __future__ import annotations

import copy
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import methods
import models
from methods import linalg
from methods.system import NOISE_FLOOR_K

from study.config import ConfigError
from study.report import markdown_table, write_table
from study.section import Section
from study.style import style
from study.sweep import MethodSpec, SweepError

#: one marker per Jacobian source (the method's colour comes from study.style)
SOURCE_MARKERS = {"fd-paper": "v", "fd-1e-3": "^", "fd-forward-opt": "s", "fd-central-opt": "D",
                  "broyden": "P", "nominal": "o"}
#: the two-sided 95 % normal quantile of the Wilson interval
Z95 = 1.959963984540054
ROUNDING_M = 1e-15       # stands for sigma when sigma = 0 (rounding error of g)
CURVATURE_STEP = 1e-3    # h of the second difference that measures M [rad]
SUMMARY_COLUMNS = [
    "arm", "system", "jacobian", "method", "noise_m", "model_error", "length_sigma_m",
    "offset_sigma_deg", "model_error_fk_m", "curvature_bound_m", "probe_rad", "scheme", "tol_m",
    "repeats", "max_iter", "attempts_allowed", "targets", "successes", "success_rate",
    "success_low", "success_high", "observations_median", "observations_vs_exact",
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
    budgets: tuple[tuple[str, int, int], ...] = ()   # (method family, max_iter, attempts)
    evidence: str = ""
    goal_methods_every_arm: tuple[str, ...] = ()     # goal cells of every arm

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
            _budgets(r.get("budgets", {})), str(r.get("evidence", "")),
            tuple(r.get("goal_methods_every_arm", ())),
        )
        if spec.seed == spec.tuning_seed:
            raise ConfigError("robustness: seed (evaluation) and tuning_seed must differ")
        if not spec.methods:
            raise ConfigError("robustness: methods must name at least one method")
        for m in spec.methods + spec.goal_methods + spec.goal_methods_every_arm:
            MethodSpec.parse(m).make()   # fail early on a bad method name or parameter
        return spec

    def budget(self, method: str) -> tuple[int, int]:
        """(max_iter, attempts) of ``method`` (a spec): its family's budget, else the default."""
        family = method.partition(":")[0]
        for name, max_iter, attempts in self.budgets:
            if name == family:
                return max_iter, attempts
        return self.max_iter, self.attempts

    def cells(self) -> list[tuple[float, tuple[float, float]]]:
        """(sigma, model error): the noise line at the goal's model error, the model-error
        line at the goal's noise, the exact plant, and the paper scheme's break line."""
        cells = [(0.0, (0.0, 0.0))]
        cells += [(s, self.goal_model_error) for s in self.noise_m]
        cells += [(self.goal_noise_m, e) for e in self.model_errors]
        return list(dict.fromkeys(cells))


def check_config(cfg: dict[str, Any], source: str = "config") -> Spec:
    """``[robustness]`` checked before anything runs: every value's range and every name,
    each a :class:`ConfigError` naming the key; returns the :class:`Spec`."""
    r = cfg["robustness"]

    def bad(key: str, what: str) -> ConfigError:
        return ConfigError(f"{source}: robustness.{key} must be {what}, got {r[key]!r}")

    def finite(v: Any, lo: float = 0.0, strict: bool = False) -> bool:
        return (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
                and (v > lo if strict else v >= lo))

    for key in ("targets", "max_iter", "attempts"):
        v = r[key]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100_000:
            raise bad(key, "an integer in [1, 100000]")
    for key in ("seed", "tuning_seed", "model_seed"):
        if isinstance(r[key], bool) or not isinstance(r[key], int) or r[key] < 0:
            raise bad(key, "an integer >= 0")
    if not finite(r["accuracy_m"], strict=True):
        raise bad("accuracy_m", "a positive finite number [m]")
    if not (finite(r["tol_fraction"], strict=True) and r["tol_fraction"] <= 1):
        raise bad("tol_fraction", "a number in (0, 1] (the stop threshold's share of accuracy_m)")
    if not finite(r["goal_noise_mm"]):
        raise bad("goal_noise_mm", "a finite number >= 0 [mm]")
    for key in ("noise_mm", "paper_break_noise_m"):
        if not all(finite(v) for v in r[key]):
            raise bad(key, "a list of finite numbers >= 0")
    def pair(e: Any) -> bool:
        return isinstance(e, list) and len(e) == 2 and all(finite(v) for v in e)

    if not all(pair(e) for e in r["model_errors_mm_deg"]):
        raise bad("model_errors_mm_deg", "a list of [length sigma mm, joint-zero sigma deg] "
                                         "pairs of finite numbers >= 0")
    if not pair(r["goal_model_error_mm_deg"]):
        raise bad("goal_model_error_mm_deg", "[length sigma mm, joint-zero sigma deg], finite >= 0")
    for key in ("arms", "goal_arms"):
        for name in r[key]:
            if name not in models.CATALOG:
                raise ConfigError(f"{source}: robustness.{key} has {name!r}; catalog arms are: "
                                  f"{', '.join(sorted(models.CATALOG))}")
    outside = [a for a in r["goal_arms"] if a not in r["arms"]]
    if outside:
        raise ConfigError(f"{source}: robustness.goal_arms has {outside} that are not in "
                          f"robustness.arms {r['arms']}")
    if not r["arms"]:
        raise bad("arms", "a non-empty list of catalog arms")
    for key in ("methods", "goal_methods", "goal_methods_every_arm"):
        for m in r.get(key, []):
            try:
                MethodSpec.parse(m).make()
            except (methods.MethodError, SweepError) as exc:
                raise ConfigError(f"{source}: robustness.{key} has {m!r}: {exc}") from exc
    try:
        return Spec.from_config(cfg)
    except methods.MethodError as exc:
        raise ConfigError(f"{source}: [robustness]: {exc}") from exc
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from exc


def _budgets(table: Any) -> tuple[tuple[str, int, int], ...]:
    """``[robustness.budgets]``: ``FAMILY = {max_iter = N, attempts = K}`` per method family."""
    if not isinstance(table, dict):
        raise ConfigError(f"robustness.budgets must be a table, got {table!r}")
    out = []
    for name, b in table.items():
        methods.entry(name)   # an unknown family -> a named error listing the valid ones
        if not isinstance(b, dict) or set(b) != {"max_iter", "attempts"}:
            raise ConfigError(f"robustness.budgets.{name} must be a table with exactly max_iter "
                              f"and attempts, got {b!r}")
        for key in ("max_iter", "attempts"):
            v = b[key]
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 100_000:
                raise ConfigError(f"robustness.budgets.{name}.{key} must be an integer in "
                                  f"[1, 100000], got {v!r}")
        out.append((str(name), int(b["max_iter"]), int(b["attempts"])))
    return tuple(out)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson's score interval of a binomial rate k / n:

        (p + z^2 / 2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n),  p = k / n

    (z = 1.96: 95 %).  Unlike p -+ z sqrt(p (1 - p) / n) it does not collapse to a point at
    k = 0 or k = n: 10 / 10 gives [0.722, 1], 50 / 50 gives [0.929, 1]."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: need 0 <= successes <= n and n >= 1, got {successes}, {n}")
    p = successes / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # at k = 0 (k = n) the lower (upper) end is exactly 0 (1); rounding must not move it
    return (0.0 if successes == 0 else max(0.0, mid - half),
            1.0 if successes == n else min(1.0, mid + half))


def decide(low: float, high: float, threshold: float) -> str:
    """"met" (the interval is at or above ``threshold``), "not met" (below it) or "undecided"."""
    if low >= threshold:
        return "met"
    if high < threshold:
        return "not met"
    return "undecided"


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
                  q0: np.ndarray, target: np.ndarray, i: int, spec: Spec, tol: float,
                  budget: tuple[int, int]) -> dict:
    system = make_system(i)
    q, tot = q0, methods.Counts()
    max_iter, attempts = budget
    t0 = time.perf_counter()
    for attempt in range(attempts):
        problem = methods.Problem(q, target, tol=tol, max_iter=max_iter, enforce_limits=True)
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


def _plan(spec: Spec) -> list[tuple[str, float, tuple[float, float], bool, int, list[str]]]:
    """(arm, sigma, model error, paper-break cell, index of the Jacobian source, methods) of
    every block of targets :func:`run_rows` solves, in its order."""
    plan = []
    sources = [label for label, _, _ in jacobian_sources(0.0, 1.0, spec.paper_probe)]
    kinds = {label: kind for label, kind, _ in jacobian_sources(0.0, 1.0, spec.paper_probe)}
    goal_cells = {(0.0, (0.0, 0.0)), (spec.goal_noise_m, spec.goal_model_error)}
    for name in spec.arms:
        cells = spec.cells() + [(s, spec.goal_model_error) for s in spec.paper_break_noise_m]
        for c, (sigma, error) in enumerate(cells):
            only_paper = c >= len(spec.cells())
            every = spec.methods + spec.goal_methods + spec.goal_methods_every_arm
            cell_methods = [m for m in dict.fromkeys(every)
                            if m in spec.methods
                            or ((sigma, error) in goal_cells
                                and (name in spec.goal_arms or m in spec.goal_methods_every_arm))]
            for j, label in enumerate(sources):
                if only_paper and label != "fd-paper":
                    continue
                kind = kinds[label]
                run = [m for m in cell_methods
                       if not (only_paper and m != spec.methods[0])
                       and (kind in methods.entry(MethodSpec.parse(m).name).systems
                            or kind == "nominal")]
                if run:
                    plan.append((name, sigma, error, only_paper, j, run))
    return plan


def run_rows(spec: Spec, log=print, progress: Any = None) -> pd.DataFrame:
    """One row per (arm, cell, Jacobian source, method, target); ``progress.step()`` after
    each target (a :class:`study.progress.Progress`, optional)."""
    rows = []
    arms: dict[str, tuple] = {}
    trues: dict[tuple, tuple] = {}
    for name, sigma, error, only_paper, j, run in _plan(spec):
        if name not in arms:
            nominal = models.load_arm(name)
            scen = draw_scenarios(nominal, spec.targets, spec.seed)
            arms[name] = (nominal, scen, curvature_bound(nominal, [qt for _, qt in scen]))
        nominal, scen, M = arms[name]
        if (name, error) not in trues:
            true = _true_arm(nominal, name, error, spec.model_seed)
            targets = [true.fk(qt) for _, qt in scen]
            fk_err = float(np.median([linalg.norm(true.fk(qt) - nominal.fk(qt))
                                      for _, qt in scen]))
            trues[name, error] = (true, targets, fk_err)
        true, targets, fk_err = trues[name, error]
        tol, repeats = stop_rule(sigma, spec)
        label, kind, params = jacobian_sources(sigma, M, spec.paper_probe)[j]

        def make_system(i, kind=kind, params=params, true=true, sigma=sigma, repeats=repeats):
            kw = dict(params, noise=sigma, seed=[spec.seed, 2, i], repeats=repeats)
            model = {"model": nominal} if kind == "nominal" else {}
            return methods.make_system(true, kind, **model, **kw)

        for mlabel in run:
            method = MethodSpec.parse(mlabel).make()
            budget = spec.budget(mlabel)
            for i, (q0, _) in enumerate(scen):
                row = _solve_target(method, make_system, nominal, true, q0, targets[i], i,
                                    spec, tol, budget)
                rows.append({
                    "arm": name, "system": kind, "jacobian": label, "method": mlabel,
                    "noise_m": sigma, "length_sigma_m": error[0],
                    "offset_sigma_deg": error[1],
                    "model_error": f"{error[0] * 1e3:g} mm / {error[1]:g} deg",
                    "model_error_fk_m": fk_err, "probe_rad": params.get("probe", np.nan),
                    "scheme": params.get("scheme", ""), "tol_m": tol, "repeats": repeats,
                    "max_iter": budget[0], "attempts_allowed": budget[1],
                    "curvature_bound_m": M, "paper_break_line": only_paper, **row,
                })
                if progress is not None:
                    progress.step()
    return pd.DataFrame(rows)


def summarize(rows: pd.DataFrame) -> pd.DataFrame:
    """The summary per (arm, system, Jacobian source, method, noise, model error), from the rows."""
    keys = ["arm", "system", "jacobian", "method", "noise_m", "model_error", "length_sigma_m",
            "offset_sigma_deg", "model_error_fk_m", "curvature_bound_m", "probe_rad", "scheme",
            "tol_m", "repeats", "max_iter", "attempts_allowed"]
    g = rows.groupby(keys, sort=False, dropna=False)
    out = g.agg(targets=("target", "size"), successes=("success", "sum"),
                success_rate=("success", "mean"),
                observations_median=("observations", "median"),
                jacobian_updates_median=("jacobian_updates", "median"),
                secant_updates_median=("secant_updates", "median"),
                joint_updates_median=("joint_updates", "median"),
                final_error_true_median_m=("final_error_true_m", "median"),
                final_error_true_p95_m=("final_error_true_m", lambda x: float(np.percentile(x, 95))),
                ).reset_index()
    out["successes"] = out.successes.astype(int)
    ci = [wilson_interval(int(k), int(n)) for k, n in zip(out.successes, out.targets)]
    out["success_low"] = [lo for lo, _ in ci]
    out["success_high"] = [hi for _, hi in ci]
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
    from matplotlib.ticker import NullLocator

    s = summary[(summary.length_sigma_m == spec.goal_model_error[0])
                & (summary.offset_sigma_deg == spec.goal_model_error[1])
                & summary.noise_m.isin(spec.noise_m)]
    arms, noises = list(spec.arms), sorted(spec.noise_m)
    fig, axes = plt.subplots(len(arms), len(noises), figsize=(3.6 * len(noises), 3.3 * len(arms)),
                             squeeze=False, sharex=True, sharey=True)
    for a, arm in enumerate(arms):
        for n, sigma in enumerate(noises):
            ax = axes[a][n]
            cell = list(s[(s.arm == arm) & (s.noise_m == sigma)].itertuples())
            at: dict[tuple[float, float], int] = {}
            for r in cell:
                x, y = r.observations_median, max(r.final_error_true_median_m, 1e-9)
                k = at.setdefault((x, y), 0)      # markers on the same point fan out sideways
                at[x, y] += 1
                met = r.success_low >= GOAL_SUCCESS
                colour = style(r.method)["color"]
                ax.scatter(x * 1.06 ** k, y, marker=SOURCE_MARKERS.get(r.jacobian, "x"), s=44,
                           facecolors=colour if met else "none", edgecolors=colour,
                           linewidths=1.3, label=f"{r.method} / {r.jacobian}")
            ax.axhline(spec.accuracy_m, color="0.5", lw=0.8, ls="--")
            ax.set_xscale("log")
            ax.set_yscale("log")
            for axis in (ax.xaxis, ax.yaxis):   # minor log ticks cost most of the drawing
                axis.set_minor_locator(NullLocator())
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
                 f"(hollow: success >= {GOAL_SUCCESS:.0%} not shown by its Wilson interval at "
                 f"{int(summary.targets.max())} targets; markers on one point set side by "
                 f"side; dashed: {spec.accuracy_m * 1e3:g} mm)", fontsize=10)
    # fixed margins: tight_layout measured every tick label of every panel (seconds per call)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12 + 0.5 / (3.3 * len(arms)), top=0.9,
                        wspace=0.08, hspace=0.25)
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return path


def _mm(x: float) -> str:
    return f"{x * 1e3:g} mm"


def _rate(r: Any) -> str:
    """``95% (19/20) [76.4%, 99.1%]``: a cell's success with its count and Wilson interval."""
    return (f"{r.success_rate:.0%} ({int(r.successes)}/{int(r.targets)}) "
            f"[{r.success_low:.1%}, {r.success_high:.1%}]")   # 94.6 % must not print as 95 %


#: the goal's success threshold and its bound on observations relative to the exact plant
GOAL_SUCCESS, GOAL_OBSERVATIONS = 0.95, 2.0


def verdict(summary: pd.DataFrame, spec: Spec) -> str:
    """A short verdict computed from the summary; a claim on a success rate is made only where
    its Wilson interval supports it (:func:`decide`)."""
    lines = []
    s = summary
    goal_e = spec.goal_model_error
    at_goal_err = (s.length_sigma_m == goal_e[0]) & (s.offset_sigma_deg == goal_e[1])
    for arm in spec.arms:
        a = s[s.arm == arm]
        g = a[at_goal_err[a.index] & (a.noise_m == spec.goal_noise_m)]
        n = int(g.targets.max()) if len(g) else spec.targets
        cheap = g[g.observations_vs_exact <= GOAL_OBSERVATIONS]
        met = cheap[cheap.success_low >= GOAL_SUCCESS].sort_values("observations_median")
        open_ = cheap[cheap.success_high >= GOAL_SUCCESS]
        head = (f"- **{arm}**, sigma = {_mm(spec.goal_noise_m)}, model error "
                f"{_mm(goal_e[0])} / {goal_e[1]:g} deg, goal success >= {GOAL_SUCCESS:.0%} with "
                f"<= {GOAL_OBSERVATIONS:g}x the exact plant's observations ({n} targets, Wilson 95 % "
                "intervals)")
        if len(met):
            b = met.iloc[0]
            lines.append(f"{head}: goal met by `{b.method}` on `{b.jacobian}`: {_rate(b)} within "
                         f"{_mm(spec.accuracy_m)} (true error median "
                         f"{b.final_error_true_median_m * 1e3:.2f} mm), median "
                         f"{b.observations_median:g} observations = {b.observations_vs_exact:.2f}x "
                         f"the exact plant's ({len(met)} of {len(g)} combinations meet it).")
        elif len(open_):
            b = open_.sort_values(["success_rate", "observations_median"],
                                  ascending=[False, True]).iloc[0]
            lines.append(f"{head}: undecided at {n} targets: {len(open_)} of {len(g)} combinations "
                         f"have an interval reaching {GOAL_SUCCESS:.0%}, none lies above it; best "
                         f"`{b.method}` on `{b.jacobian}`: {_rate(b)}, "
                         f"{b.observations_vs_exact:.2f}x the exact plant's observations.")
        elif len(g):
            b = g.sort_values(["success_rate", "observations_median"], ascending=[False, True]).iloc[0]
            lines.append(f"{head}: goal NOT met (every interval within the observation bound lies "
                         f"below {GOAL_SUCCESS:.0%}); best `{b.method}` on `{b.jacobian}`: {_rate(b)}, "
                         f"{b.observations_vs_exact:.2f}x the exact plant's observations.")
        paper = a[at_goal_err[a.index] & (a.jacobian == "fd-paper") & (a.method == spec.methods[0])]
        paper = paper.sort_values("noise_m")
        if len(paper):
            p0 = paper.iloc[0]
            half = 0.5 * p0.success_low
            broken = paper[paper.success_high < half]
            if len(broken):
                where = (f"its success is below half its exact-plant success ({_rate(p0)}; interval "
                         f"entirely below half its lower end) from sigma = "
                         f"{broken.noise_m.iloc[0]:.3g} m on")
            else:
                where = ("no sigma of this grid puts its success interval below half its "
                         f"exact-plant success ({_rate(p0)})")
            parts = ", ".join(f"{r.noise_m:.3g} m: {r.successes}/{r.targets}"
                              for r in paper.itertuples())
            d = spec.paper_probe
            lines.append(f"  The paper's scheme (`{spec.methods[0]}`, forward differences, probe "
                         f"{d:g} rad): {where}; the probe turns sigma into a Jacobian error of "
                         f"about 2 sigma / d = {2 / d:.3g} sigma per entry.  Successes by sigma: "
                         f"{parts}.")
        for sigma in sorted(x for x in spec.noise_m if x > 0):
            c = a[at_goal_err[a.index] & (a.noise_m == sigma)]
            p = c[(c.jacobian == "fd-paper") & (c.method == spec.methods[0])]
            alt = c[c.jacobian != "fd-paper"].sort_values(
                ["success_rate", "observations_median"], ascending=[False, True])
            if len(p) and len(alt):
                p, b = p.iloc[0], alt.iloc[0]
                if b.success_low > p.success_high:
                    diff = (f"higher, the intervals disjoint: +"
                            f"{(b.success_rate - p.success_rate) * 100:.0f} points")
                elif p.success_low > b.success_high:
                    diff = "lower, the intervals disjoint"
                else:
                    diff = f"not distinguishable from it at {int(b.targets)} targets"
                lines.append(f"  At sigma = {_mm(sigma)}: paper scheme {_rate(p)} "
                             f"(median {p.observations_median:g} observations), best alternative "
                             f"`{b.method}` on `{b.jacobian}` {_rate(b)} ({diff}) with "
                             f"{b.observations_median:g} "
                             f"({p.observations_median / b.observations_median:.1f}x fewer).")
    return "\n".join(lines) + "\n"


def markdown(summary: pd.DataFrame, spec: Spec, rel: str = "robustness",
            evidence: dict[str, Any] | None = None) -> str:
    """The index section: the verdict, the figure and a compact table at the goal point.

    ``evidence`` (:func:`load_evidence`): a committed larger run of the same config; when it is
    usable its verdict is the section's, and this run's small table follows as a check."""
    e = spec.goal_model_error
    goal = summary[(summary.noise_m == spec.goal_noise_m) & (summary.length_sigma_m == e[0])
                   & (summary.offset_sigma_deg == e[1])]
    cols = ["arm", "method", "jacobian", "max_iter", "attempts_allowed", "success_rate",
            "success_low", "success_high", "observations_median", "observations_vs_exact",
            "final_error_true_median_m"]
    budgets = "; ".join(f"`{name}` {m} joint updates x {k} attempts" for name, m, k in spec.budgets)
    head = [
        "## Robustness: noisy sensor, slightly wrong model\n",
        f"{spec.targets} targets per arm in this run (evaluation seed {spec.seed}; stop-rule "
        f"constants chosen on tuning seed {spec.tuning_seed}), success = true noise-free error < "
        f"{_mm(spec.accuracy_m)}, stop threshold {spec.tol_fraction:g} x that with readings near "
        f"the target averaged (each counted), joint limits enforced.  Budget: up to "
        f"{spec.attempts} attempts of {spec.max_iter} joint updates"
        + (f", except {budgets} (their steps are a fraction of the line each)" if budgets else "")
        + ".  The true arm is the nominal "
        f"URDF with seeded joint-origin displacements and joint-zero offsets (model seed "
        f"{spec.model_seed}).  `observations_vs_exact` divides by the same method and Jacobian "
        "source on the exact plant (sigma = 0, no model error).  Success intervals: Wilson 95 % "
        "score intervals of k successes in n targets; a verdict is stated only where the "
        "interval lies on one side of its threshold.  Probes: d = 2 sqrt(sigma / M) "
        "(forward) and (3 sigma / M)^(1/3) (central) with M, the largest ||d^2 g / dq_i^2|| on "
        "the nominal model, = " + ", ".join(
            f"{m:.3g} m/rad^2 ({a})" for a, m in
            summary.groupby("arm", sort=False).curvature_bound_m.first().items()) + ".\n"]
    if evidence and evidence.get("summary") is not None:
        es = evidence["spec"]
        head += [f"**Verdicts from the committed larger run** [{evidence['rel']}/summary.md]"
                 f"({evidence['rel']}/summary.md) ({es.targets} targets per arm, the same config "
                 f"otherwise, code version `{evidence['code_version']}`; regenerate: "
                 f"`{EVIDENCE_COMMAND}`):\n", verdict(evidence["summary"], es),
                 f"This run ({spec.targets} targets per arm), as a check:\n",
                 verdict(summary, spec)]
    else:
        if evidence:
            head.append(f"No usable larger run ({evidence['why']}); the verdicts are this run's "
                        f"{spec.targets} targets per arm.\n")
        head.append(verdict(summary, spec))
    return "\n".join(head + [
        f"![robustness]({rel}/accuracy_vs_observations.png)\n",
        f"At sigma = {_mm(spec.goal_noise_m)}, model error {_mm(e[0])} / {e[1]:g} deg (this run):\n",
        markdown_table(goal[cols]),
        f"All cells: [{rel}/summary.md]({rel}/summary.md), rows: `{rel}/runs.csv`.\n",
    ])


#: how the committed larger run is made (``[robustness] evidence`` names its folder)
EVIDENCE_COMMAND = ("python -m study.robustness --config study/robustness_large.toml "
                    "--into reports/robustness_large --jobs 2")
#: keys of ``[robustness]`` a larger run may differ in and still stand for this config
EVIDENCE_FREE_KEYS = ("targets", "evidence", "enabled")
PROJECT_ROOT = Path(__file__).resolve().parents[2]


def _spec_record(cfg: dict[str, Any]) -> dict[str, Any]:
    """What a run of this section depends on: its config section, the probe and the code."""
    from study.engine import code_version

    r = {k: v for k, v in cfg["robustness"].items() if k not in EVIDENCE_FREE_KEYS}
    return {"robustness": r, "probe": cfg["unknown"]["probe"], "code_version": code_version(),
            "targets": cfg["robustness"]["targets"]}


def load_evidence(cfg: dict[str, Any], out: Path) -> dict[str, Any] | None:
    """The larger run named by ``[robustness] evidence`` (a folder relative to the project),
    if it was made by this code with this config but its number of targets: ``{"summary",
    "spec", "rel", "code_version"}``; ``{"summary": None, "why": ...}`` when it is missing or
    stale; None when no evidence is configured."""
    import json

    name = str(cfg["robustness"].get("evidence", ""))
    if not name:
        return None
    folder = PROJECT_ROOT / name
    record, summary_csv = folder / "spec.json", folder / "summary.csv"
    if not (record.is_file() and summary_csv.is_file()):
        return {"summary": None, "why": f"`{name}` has no spec.json and summary.csv; make it with "
                                         f"`{EVIDENCE_COMMAND}`"}
    made = json.loads(record.read_text())
    now = _spec_record(cfg)
    if made.get("code_version") != now["code_version"]:
        return {"summary": None, "why": f"`{name}` was made by code version "
                                         f"`{made.get('code_version')}`, this run is "
                                         f"`{now['code_version']}`; rerun `{EVIDENCE_COMMAND}`"}
    if (made.get("robustness"), made.get("probe")) != (now["robustness"], now["probe"]):
        diff = sorted(k for k in set(made.get("robustness", {})) | set(now["robustness"])
                      if made.get("robustness", {}).get(k) != now["robustness"].get(k))
        return {"summary": None, "why": f"`{name}` was made with another [robustness] config "
                                         f"(keys {diff or ['unknown.probe']}); rerun "
                                         f"`{EVIDENCE_COMMAND}`"}
    big = copy.deepcopy(cfg)
    big["robustness"]["targets"] = int(made["targets"])
    try:
        rel = os.path.relpath(folder, out.resolve())
    except ValueError:   # another drive: link by absolute path
        rel = str(folder)
    return {"summary": pd.read_csv(summary_csv), "spec": Spec.from_config(big),
            "rel": Path(rel).as_posix(), "code_version": made["code_version"]}


def _arm_rows(spec: Spec) -> pd.DataFrame:
    return run_rows(spec, log=None)


def run_rows_parallel(spec: Spec, jobs: int, progress: Any = None) -> pd.DataFrame:
    """:func:`run_rows` with the arms spread over ``jobs`` processes (spawned); the rows are
    those of the serial run (each arm's rows depend on that arm alone), in its order."""
    import dataclasses
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    if jobs <= 1 or len(spec.arms) <= 1:
        return run_rows(spec, None, progress)
    parts = [dataclasses.replace(spec, arms=(a,)) for a in spec.arms]
    with ProcessPoolExecutor(max_workers=min(jobs, len(parts)),
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = [pool.submit(_arm_rows, p) for p in parts]
        frames = []
        for part, f in zip(parts, futures):
            frames.append(f.result())
            if progress is not None:
                progress.step(solve_count(part))
    return pd.concat(frames, ignore_index=True)


def run_robustness(cfg: dict[str, Any], out: Path, log=print, progress: Any = None,
                   jobs: int = 1) -> dict[str, Any]:
    """Run the section and write ``out`` (runs.csv, summary.csv/md, the figure, spec.json:
    the config section and code version it was made with); ``jobs`` > 1 spreads the arms
    over that many processes (:func:`run_rows_parallel`)."""
    import json

    spec = Spec.from_config(cfg)
    out.mkdir(parents=True, exist_ok=True)
    rows = run_rows_parallel(spec, jobs, progress)
    summary = summarize(rows)
    written = [out / "runs.csv"]
    rows.to_csv(written[0], index=False, float_format="%.10g")
    written += write_table(summary, out, "summary", "Robustness: every cell",
                           note=verdict(summary, spec))
    written.append(accuracy_figure(summary, spec, out / "accuracy_vs_observations.png"))
    (out / "spec.json").write_text(json.dumps(_spec_record(cfg), indent=1, sort_keys=True) + "\n")
    written.append(out / "spec.json")
    return {"spec": spec, "rows": rows, "summary": summary, "written": written}


def task(cfg: dict[str, Any], out: str, progress: bool = False, here: bool = True
         ) -> dict[str, Any]:
    """The robustness section into ``out/robustness`` (a :mod:`study.helper` task)."""
    from study.progress import Progress

    bar = Progress("robustness", solve_count(Spec.from_config(cfg)), "solves",
                   enabled=progress, live=None if here else False)
    res = run_robustness(cfg, Path(out) / "robustness", progress=bar)
    bar.close()
    return res


def section(res: dict[str, Any], cfg: dict[str, Any], out: Path) -> Section:
    """The result of :func:`task` with the committed larger run it names (``evidence``)."""
    res = {**res, "evidence": load_evidence(cfg, out)}
    return Section("robustness", {"robustness": res}, list(res["written"]))


def solve_count(spec: Spec) -> int:
    """How many target solves :func:`run_rows` makes (the progress line's total)."""
    return sum(len(plan[5]) for plan in _plan(spec)) * spec.targets


def index_section(tables: dict[str, Any]) -> str:
    """The index's robustness section ('' when the stage did not run)."""
    res = tables.get("robustness")
    return markdown(res["summary"], res["spec"], evidence=res.get("evidence")) if res else ""


def main(argv: list[str] | None = None) -> int:
    """``python -m study.robustness [--config FILE] [--out DIR | --into DIR]``: this section alone."""
    import argparse

    from study.config import load_config

    p = argparse.ArgumentParser(prog="python -m study.robustness", description=main.__doc__)
    p.add_argument("--config", help="TOML file overriding study/default.toml")
    p.add_argument("--out", default="reports", help="output folder (writes OUT/robustness/)")
    p.add_argument("--into", metavar="DIR",
                   help="write into DIR itself instead of OUT/robustness/ (the larger run: "
                        "--config study/robustness_large.toml --into reports/robustness_large)")
    p.add_argument("--jobs", type=int, default=1,
                   help="processes, one arm each (default 1; the rows are the same)")
    args = p.parse_args(argv)
    folder = Path(args.into) if args.into else Path(args.out) / "robustness"
    try:
        cfg = load_config(args.config)
        t = time.perf_counter()
        from study.progress import Progress

        bar = Progress("robustness", solve_count(Spec.from_config(cfg)), "solves")
        res = run_robustness(cfg, folder, progress=bar, jobs=args.jobs)
        bar.close()
    except (ConfigError, methods.MethodError, models.ModelError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(verdict(res["summary"], res["spec"]))
    print(f"wrote {folder} in {time.perf_counter() - t:.1f} s")
    return 0

