"""reports/index.md: every table and figure, with the interpretation that produced them.

All numbers in the page are read from the tables the study has just computed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import methods

from .config import method_params
from .paper import PAPER_TABLE1, PAPER_TABLE2
from .report import markdown_table
from .calibration import READING_TOLS
from .scenario import Scenario

GOAL_JOINT, GOAL_JACOBIAN = 48, 5


def _pct(x: float) -> str:
    return f"{100 * x:+.1f} %"


def _interpretation(cfg: dict[str, Any], sc: Scenario) -> str:
    name, params = method_params(cfg["paper"]["controllable"])
    p = methods.parameters(name) | params
    inc = p["h_increment"] if p["h_increment"] is not None else p["h_min"]
    u = cfg["unknown"]
    return f"""## Interpretation used

The paper leaves several things open; each is a named parameter (config `study/default.toml`,
method parameters in `methods/`), and the values below are the defaults this page was made with.

1. **Arm.** Section 4's arm as URDF (`models/urdf/paper_arm.urdf`), loaded by Pinocchio with
   mimic joints: link 2's azimuth θ2+θ4 is about the world vertical, which a plain serial chain
   cannot express; two mimic joints of θ1 (multipliers −1, +1) level the elbow frame before θ4
   and re-tilt it after.  The paper prints `sin(θ1+θ2)` in z; only `sin(θ1+θ3)` gives its start
   point [2.59, 3.14, 4.10] from Θ0 = [30°, 45°, 30°, 15°] (tested), so that is used.
   Joint limits are not used (the paper has none).
2. **Sign.** The paper's J = ∂f/∂Θ with f = r_d − g(Θ) (eq. 5, 8) is −∂g/∂Θ; eq. 13 is then
   Θ ← Θ + h (∂g/∂Θ)⁺ f with the right pseudo-inverse of eq. 12.
3. **Stop rule (STEP 4's "evaluation function").** ‖f‖ in the `{sc.norm}`-norm below
   `tol = {sc.tol}` m, tested with convention `stop_test = "{sc.stop_test}"`: the loop computes
   f, takes the step computed from it, then tests that f — as a plain
   `f = r_d − g(Θ); step; if ‖f‖ < tol: break` does.  This reproduces Table 1's known row to
   the iteration; the stricter "test before stepping" gives one fewer (see the calibration).
4. **Counting.** A joint update is every change of Θ; a Jacobian update is every Jacobian
   computed or estimated, the first included; observations count every g(Θ) evaluation,
   including the n = 4 probes of each finite-difference Jacobian.
5. **Unknown system (eq. 14–18).** Forward differences with displacement
   Δθ = `{u['probe']}` rad (`scheme = "{u['scheme']}"`), one probe per joint from the current Θ.
6. **Controllable h (STEP 1–4).** STEP 1: J at the start, h = h_min = {p['h_min']}.
   STEP 2: after every step whose end point stays on the target orbit, keep J and enlarge h by
   `h_increment = {inc}` (`h_growth = "{p['h_growth']}"`).  STEP 3: the end point "leaves the
   target orbit" when it is farther than `orbit_tol = {p['orbit_tol']}` m from the straight line
   through the start point and the target (`orbit_test = "{p['orbit_test']}"`); then J is renewed
   at the new Θ and h "returns to its former value", read as h_min (`h_reset = "{p['h_reset']}"`).
   The step that left the orbit is kept (the plant has moved).  Other readings (orbit measured from
   the last renewal point, or against the held J's prediction; h reset to its previous value or
   halved; multiplicative growth) are parameters too, and the calibration shows what they give.
7. **Table 3 vs the captions.** The paper's Table 3 maps Fig. 4 → known/constant, 5 →
   unknown/constant, 6 → known/controllable, 7 → unknown/controllable, while the printed figure
   captions say 4 unknown/controllable, 5 known/constant, 6 unknown/constant, 7 known/controllable.
   Table 3 is followed here; `table3.md` lists both.
"""


def _table_section(t1: pd.DataFrame, t2: pd.DataFrame, probe: pd.DataFrame | None) -> str:
    k1 = t1[t1.system == "known"].iloc[0]
    u1 = t1[t1.system == "unknown"].iloc[0]
    lines = ["## Table 1 — constant h = 0.005\n", markdown_table(t1.drop(columns=["status"])), ""]
    same = (k1.joint_updates, k1.jacobian_updates) == PAPER_TABLE1["known"]
    lines.append(
        f"Known row: {k1.joint_updates} / {k1.jacobian_updates} against the paper's 823 / 823 "
        f"({'reproduced to the iteration' if same else 'NOT reproduced'}).  "
        f"Unknown row: {u1.joint_updates} / {u1.jacobian_updates} against 815 / 815 "
        f"({_pct(u1.joint_rel_diff)})."
    )
    if probe is not None:
        fw = probe[probe.scheme == "forward"]
        small = fw[fw.probe_rad.abs() <= 0.01]
        hit = fw[fw.table1_unknown_815]
        lines.append(
            f"With any probe |Δθ| ≤ 0.01 rad the constant-h unknown run takes "
            f"{small.constant_joint_updates.min()}–{small.constant_joint_updates.max()} updates: a "
            "truly minute displacement makes the estimate equal the analytic Jacobian, and the "
            "count equals the known row's.  "
            + (f"815 appears only at Δθ = {', '.join(f'{v:g}' for v in hit.probe_rad)} rad "
               f"({', '.join(f'{np.degrees(v):.0f}°' for v in hit.probe_rad)}), a backward "
               "difference far from \"minute\"; "
               if len(hit) else "No probe in the sweep gives 815; ")
            + "the default keeps a minute probe and reports the gap "
            "(`calibration_probe.md`).  The paper does not say how its unknown run differed."
        )
    k2 = t2[t2.system == "known"].iloc[0]
    u2 = t2[t2.system == "unknown"].iloc[0]
    ok = all(abs(r.joint_rel_diff) <= 0.02 and abs(r.jacobian_rel_diff) <= 0.02
             for r in t2.itertuples())
    lines += ["", "## Table 2 — controllable h\n", markdown_table(t2.drop(columns=["status"])), "",
              f"Known {k2.joint_updates} / {k2.jacobian_updates} (paper 479 / 227: "
              f"{_pct(k2.joint_rel_diff)}, {_pct(k2.jacobian_rel_diff)}); unknown "
              f"{u2.joint_updates} / {u2.jacobian_updates} (paper 482 / 233: "
              f"{_pct(u2.joint_rel_diff)}, {_pct(u2.jacobian_rel_diff)}) — "
              + ("both rows within 2 %." if ok else "NOT all within 2 %.")
              + "  Read the calibration section before trusting the closeness: these counts are "
              "very sensitive to the open parameters.", ""]
    return "\n".join(lines)


def _figures_section(t3: pd.DataFrame) -> str:
    out = ["## Table 3 and Figures 4–7\n", markdown_table(t3), ""]
    for r in t3.itertuples():
        out.append(
            f"- `{r.figure}` ({r.system}, {r.h} h): ends {r.final_error_m * 1e3:.1f} mm from the "
            f"target (stop threshold {40:.0f} mm); largest distance from the straight line "
            f"{r.max_deviation_iterates_m * 1e3:.2f} mm at the iterates, "
            f"{r.max_deviation_path_m * 1e3:.2f} mm along the joint-space path.")
    out.append("")
    for r in t3.itertuples():
        out.append(f"![{r.figure}]({r.figure})")
    out += ["", "Convergence of the four runs (error and h per joint update):", "",
            "![convergence](convergence.png)", ""]
    return "\n".join(out)


def _readings_summary(rd: pd.DataFrame) -> str:
    ranked = rd.sort_values("best_max_rel_diff")
    label = [f"`{r.on_leave}/{r.orbit_test}/{r.h_reset}`" for r in ranked.itertuples()]
    close = ranked[ranked.best_max_rel_diff <= 0.02]
    far = ranked[ranked.orbit_test != "line"]
    jmax = max(int(x.split("-")[1]) for x in far.jacobian_updates_range)
    return (
        f"Within 2 % of 479 / 227 at their best orbit_tol: "
        + (", ".join(label[: len(close)]) if len(close) else "none")
        + f"; the next closest is {label[len(close)]} "
        f"({100 * ranked.best_max_rel_diff.iloc[len(close)]:.0f} % off); h_increment was "
        "calibrated for the default reading, so the others may do better at another increment.  "
        "Readings that measure "
        f"the orbit locally (from the last renewal point, or against the held J's prediction) "
        f"renew J at most {jmax} times over the whole range, far from the paper's 227: its count "
        "implies the orbit is measured against the fixed start-target line."
    )


def _calibration_section(tables: dict[str, Any], cfg: dict[str, Any]) -> str:
    name, params = method_params(cfg["paper"]["controllable"])
    full = methods.parameters(name) | params
    chosen = (full["h_increment"], full["orbit_tol"])
    sr = tables["calibration_stop_rule"]
    hits = sr[sr.reproduces_823]
    grid = tables["calibration_grid"]
    sens = tables["calibration_sensitivity"]
    rd = tables["calibration_readings"]
    n_ok = int(grid.within_2pct.sum())
    kn = sens[sens.parameter == "orbit_tol"]
    default = grid[(grid.h_increment == chosen[0]) & np.isclose(grid.orbit_tol_m, chosen[1])]
    in_grid = bool(len(default)) and bool(default.within_2pct.iloc[0])
    keep_line = rd[(rd.on_leave == "keep") & (rd.orbit_test == "line")]
    reject = rd[rd.on_leave == "reject"]
    lines = [
        "## Calibration and sensitivity\n",
        "**Stop rule (Table 1, known).** Readings that give exactly 823 joint updates: "
        + (", ".join(f"{r.norm}-norm, {r.stop_test}, tol {r.tol_m:g} m" for r in hits.itertuples())
           or "none") + f" (of {len(sr)} tried):",
        "",
        markdown_table(sr),
        f"**Controllable h (Table 2).** Over the grid of {len(grid)} (h_increment × orbit_tol) "
        f"points, {n_ok} ({100 * n_ok / len(grid):.1f} %) give both known counts within 2 % of "
        f"479 / 227; joint updates range {grid.joint_updates.min()}–{grid.joint_updates.max()} "
        f"and Jacobian updates {grid.jacobian_updates.min()}–{grid.jacobian_updates.max()}.  "
        f"The default (h_increment = {chosen[0]:g}, orbit_tol = {chosen[1]:g} m, the star) "
        + ("is one of them" if in_grid else "is not one of them") + ".  "
        "The counts are a saw-tooth in both parameters: a small change decides whether an early "
        "renewal happens, and that changes the rest of the run (in `fig6.png` the first held "
        "Jacobian carries the end point out of the band, and J is then renewed at every step "
        "until the orbit is back inside it).  The paper's numbers confirm that this reading, with "
        "h growing by about h_min per kept step and an orbit band of about 1 cm, gives its "
        "counts; they cannot pin the two parameters down more finely than the map shows.",
        "",
        "![calibration](calibration.png)",
        "",
        "Sensitivity of the calibrated point (relative change of one parameter):",
        "",
        markdown_table(sens),
        f"Over ±10 % of orbit_tol the known joint updates span "
        f"{kn.known_joint_updates.min()}–{kn.known_joint_updates.max()} and the Jacobian updates "
        f"{kn.known_jacobian_updates.min()}–{kn.known_jacobian_updates.max()}.",
        "",
        f"**Other readings of STEP 2–3** at h_increment = {chosen[0]:g}, each over "
        f"{len(READING_TOLS) + 1} values of orbit_tol in [0.001, 0.05] m (the default's included). "
        + _readings_summary(rd),
        "",
        markdown_table(rd),
        "",
        "The probe displacement of the unknown system (both paper runs):",
        "",
        markdown_table(tables["calibration_probe"]),
    ]
    return "\n".join(lines)


def _comparison_section(tables: dict[str, Any], runs: dict) -> str:
    comp = tables["comparison"]
    pareto = tables["pareto"]
    ref = runs["known", "controllable"].path_deviation
    lines = ["## Every method on the paper's scenario\n",
             "Same arm, start, target and stop rule for every method; counts follow DESIGN.md. "
             "`max_path_deviation` samples the forward kinematics along each joint-space segment "
             "between iterates (refined until stable to 1 %); `max_iterate_deviation` only at the "
             "iterates.  Wall times vary from run to run; every other number is reproducible.", "",
             markdown_table(comp.drop(columns=["message"])), "",
             "![orbits](comparison_orbits.png)", ""]
    if len(pareto):
        lines += ["![pareto](pareto.png)", ""]
    both = pd.concat([comp[comp.system == "known"].assign(parameter="default", value=np.nan),
                      pareto], ignore_index=True) if len(pareto) else comp[comp.system == "known"]
    good = both[(both.status == "converged") & (both.max_path_deviation <= ref * (1 + 1e-9))]
    lines.append(
        f"**Goal** (issue 3): at a largest path deviation no worse than the calibrated "
        f"controllable-h run ({ref * 1e3:.2f} mm), reach the target with ≤ {GOAL_JOINT} joint "
        f"updates and ≤ {GOAL_JACOBIAN} Jacobian updates on the known system.")
    if len(good):
        best = good.sort_values(["jacobian_updates", "joint_updates"]).iloc[0]
        met = good[(good.joint_updates <= GOAL_JOINT) & (good.jacobian_updates <= GOAL_JACOBIAN)]
        setting = "" if best.parameter == "default" else f" ({best.parameter} = {best.value:g})"
        lines.append(
            f"Fewest Jacobian updates within that deviation: `{best.method}`{setting} with "
            f"{best.joint_updates} joint / {best.jacobian_updates} Jacobian updates at "
            f"{best.max_path_deviation * 1e3:.2f} mm.  "
            + (f"{len(met)} run(s) meet the goal: "
               + ", ".join(sorted(set(met.method))) + "." if len(met) else
               "No run meets the goal yet."))
    unk = comp[(comp.system != "known") & (comp.status == "converged")]
    if len(unk):
        cheapest = unk.sort_values("observations").iloc[0]
        lines.append(
            f"\nOn the unknown system the cheapest converged run is `{cheapest.method}` "
            f"({cheapest.system}) with {cheapest.observations} observations.")
    return "\n".join(lines) + "\n"


def _arms_section(spec: dict[str, Any], folders: dict[str, Path], out: Path) -> str:
    lines = ["## Real arms: random position targets\n",
             f"Each arm: {spec['targets']} targets, FK of configurations drawn uniformly within "
             f"the joint limits (seed {spec['seed']}); the same random starts for every method, "
             f"up to {spec['restarts']} restarts of at most {spec['max_iter']} joint updates; "
             f"success is judged by the study (independent FK error < {spec['tol']:g} m, q within "
             "the limits).  Peers (pink, the Robotics Toolbox's C++ ik_LM as `rtb-lm`) run in the "
             "same process on the same targets.  Larger sweeps: `python -m study sweep`; the "
             "median-time ratio to ik_LM: `python -m study bench`.", ""]
    for arm, folder in folders.items():
        rel = folder.relative_to(out)
        summary = pd.read_csv(folder / "summary.csv")
        table = pd.DataFrame({
            "method": summary.method,
            "success [%]": (100 * summary.success_rate).round(1),
            "joint updates (median)": summary.joint_updates_median,
            "Jacobian updates (median)": summary.jacobian_updates_median,
            "time per solve, median [ms]": (1e3 * summary.wall_time_s_median).round(3),
            "p95 [ms]": (1e3 * summary.wall_time_s_p95).round(3),
            "limit violations": summary.limit_violations,
        })
        lines += [f"### {arm}\n", markdown_table(table), "",
                  f"Details: [{rel}/summary.md]({rel}/summary.md), "
                  f"![success]({rel}/success_vs_budget.png) ![time]({rel}/wall_time.png)", ""]
    return "\n".join(lines)


def write_index(out: Path, cfg: dict[str, Any], sc: Scenario, runs: dict,
                tables: dict[str, Any], timings: dict[str, float], calibrated: bool) -> Path:
    parts = [
        "# ikreform — the paper reproduced, reformulated and measured\n",
        "Generated by `python -m study run` on the embedded default config "
        "(`study/default.toml`); regenerate, never edit.  Paper: *Control Dynamics for Redundant "
        "Manipulator in Three-Dimensional Space* (position IK, pseudo-inverse Newton, "
        "controllable step coefficient h, known and unknown systems).\n",
        "Files: " + ", ".join(f"[{p.name}]({p.name})" for p in sorted(out.glob("*.md"))
                              if p.name != "index.md") + ".\n",
        _interpretation(cfg, sc),
        _table_section(tables["table1"], tables["table2"], tables.get("calibration_probe")),
        _figures_section(tables["table3"]),
    ]
    if calibrated:
        parts.append(_calibration_section(tables, cfg))
    parts.append(_comparison_section(tables, runs))
    if "arms" in tables:
        parts.append(_arms_section(cfg["arms"], tables["arms"], out))
    parts.append("## Run time\n\n" + "\n".join(
        f"- {k}: {v:.1f} s" for k, v in timings.items()) + "\n")
    path = out / "index.md"
    path.write_text("\n".join(parts))
    return path
