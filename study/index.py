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


GROWTH = {"add": "enlarge h by `h_increment = {inc:g}` (`h_growth = \"add\"`)",
          "mul": "multiply h by `h_factor = {fac:g}` (`h_growth = \"mul\"`)"}
RESET = {"h_min": "read as h_min", "previous": "read as its value before the last enlargement",
         "half": "read as half its value (at least h_min)"}
ORBIT = {"line": "from the straight line through the start point and the target",
         "local": "from the line through the point where J was last renewed and the target",
         "predicted": "from the end point the held J predicted for that step"}
ON_LEAVE = {"keep": "The step that left the orbit is kept (the plant has moved).",
            "reject": "The step that left the orbit is rejected: Θ stays, J is renewed there and "
                      "the step is retried."}


def controllable_params(cfg: dict[str, Any]) -> dict[str, Any]:
    """Every parameter of the controllable-h run: method defaults updated by the config."""
    name, params = method_params(cfg["paper"]["controllable"])
    p = methods.parameters(name) | params
    if p.get("h_increment") is None:
        p["h_increment"] = p["h_min"]
    return p


def constant_h(cfg: dict[str, Any]) -> float:
    name, params = method_params(cfg["paper"]["constant"])
    return (methods.parameters(name) | params)["h"]


def _interpretation(cfg: dict[str, Any], sc: Scenario, r0: np.ndarray) -> str:
    p = controllable_params(cfg)
    u = cfg["unknown"]
    q0 = ", ".join(f"{v:g}°" for v in cfg["scenario"]["q0_deg"])
    growth = GROWTH[p["h_growth"]].format(inc=p["h_increment"], fac=p["h_factor"])
    return f"""## Interpretation used

The paper leaves several things open; each is a named parameter (config `study/default.toml`,
method parameters in `methods/`), and the values below are the ones this page was made with.

1. **Arm.** Section 4's arm as URDF (`models/urdf/paper_arm.urdf`), loaded by Pinocchio with
   mimic joints: link 2's azimuth θ2+θ4 is about the world vertical, which a plain serial chain
   cannot express; two mimic joints of θ1 (multipliers −1, +1) level the elbow frame before θ4
   and re-tilt it after.  The paper prints `sin(θ1+θ2)` in z; only `sin(θ1+θ3)` gives its start
   point [2.59, 3.14, 4.10] (the URDF gives [{", ".join(f"{v:.4f}" for v in r0)}] from
   Θ0 = [{q0}]), so that is used.  Joint limits are not used (the paper has none).
2. **Sign.** The paper's J = ∂f/∂Θ with f = r_d − g(Θ) (eq. 5, 8) is −∂g/∂Θ; eq. 13 is then
   Θ ← Θ + h (∂g/∂Θ)⁺ f with the right pseudo-inverse of eq. 12.
3. **Stop rule (STEP 4's "evaluation function").** ‖f‖ in the `{sc.norm}`-norm below
   `tol = {sc.tol:g}` m, tested with convention `stop_test = "{sc.stop_test}"` ("after_step":
   the loop computes f, takes the step computed from it, then tests that f, as a plain
   `f = r_d − g(Θ); step; if ‖f‖ < tol: break` does; "before_step" tests before stepping).
   The calibration below shows which readings reproduce Table 1.
4. **Counting.** A joint update is every change of Θ; a Jacobian update is every Jacobian
   computed or estimated, the first included; observations count every g(Θ) evaluation,
   including the n = {sc.arm.dof} probes of each finite-difference Jacobian.
5. **Unknown system (eq. 14–18).** Differences with displacement Δθ = `{u['probe']:g}` rad
   (`scheme = "{u['scheme']}"`), one probe per joint from the current Θ.
6. **Controllable h (STEP 1–4).** STEP 1: J at the start, h = h_min = {p['h_min']:g}.
   STEP 2: after every step whose end point stays on the target orbit, keep J and {growth}, up
   to h_max = {p['h_max']:g}.  STEP 3: the end point "leaves the target orbit" when it is
   farther than `orbit_tol = {p['orbit_tol']:g}` m {ORBIT[p['orbit_test']]}
   (`orbit_test = "{p['orbit_test']}"`); then J is renewed and h "returns to its former value",
   {RESET[p['h_reset']]} (`h_reset = "{p['h_reset']}"`).  {ON_LEAVE[p['on_leave']]}  The other
   readings are parameters too, and the calibration shows what they give.
7. **Table 3 vs the captions.** The paper's Table 3 maps Fig. 4 → known/constant, 5 →
   unknown/constant, 6 → known/controllable, 7 → unknown/controllable, while the printed figure
   captions say 4 unknown/controllable, 5 known/constant, 6 unknown/constant, 7 known/controllable.
   Table 3 is followed here; `table3.md` lists both.
"""


def _pair(t: tuple[int, int]) -> str:
    return f"{t[0]} / {t[1]}"


def _table_section(t1: pd.DataFrame, t2: pd.DataFrame, probe: pd.DataFrame | None,
                   h: float) -> str:
    k1 = t1[t1.system == "known"].iloc[0]
    u1 = t1[t1.system == "unknown"].iloc[0]
    lines = [f"## Table 1 — constant h = {h:g}\n", markdown_table(t1.drop(columns=["status"])), ""]
    ours_k = (k1.joint_updates, k1.jacobian_updates)
    same = ours_k == PAPER_TABLE1["known"]
    lines.append(
        f"Known row: {_pair(ours_k)} against the paper's {_pair(PAPER_TABLE1['known'])} "
        f"({'reproduced to the iteration' if same else 'NOT reproduced'}).  "
        f"Unknown row: {u1.joint_updates} / {u1.jacobian_updates} against "
        f"{_pair(PAPER_TABLE1['unknown'])} ({_pct(u1.joint_rel_diff)})."
    )
    if probe is not None:
        paper_u = PAPER_TABLE1["unknown"][0]
        fw = probe[probe.scheme == "forward"]
        small = fw[fw.probe_rad.abs() <= 0.01]
        lo, hi = int(small.constant_joint_updates.min()), int(small.constant_joint_updates.max())
        hit = fw[fw.constant_joint_updates == paper_u]
        relation = (f"exactly the known row's {k1.joint_updates}" if lo == hi == k1.joint_updates
                    else f"within {max(abs(lo - k1.joint_updates), abs(hi - k1.joint_updates))} "
                         f"of the known row's {k1.joint_updates}")
        lines.append(
            f"With forward probes |Δθ| ≤ 0.01 rad the constant-h unknown run takes "
            f"{lo}–{hi} updates, {relation}: a small displacement makes the estimate close to "
            "the analytic Jacobian.  "
            + (f"{paper_u} appears only at Δθ = "
               + ", ".join(f"{v:g} rad ({np.degrees(v):.0f}°)" for v in hit.probe_rad)
               + ", far from a \"minute\" displacement; "
               if len(hit) else f"No probe in the sweep gives {paper_u}; ")
            + "the default keeps a minute probe and reports the gap "
            "(`calibration_probe.md`).  The paper does not say how its unknown run differed."
        )
    within = all(abs(r.joint_rel_diff) <= 0.02 and abs(r.jacobian_rel_diff) <= 0.02
                 for r in t2.itertuples())
    text = "; ".join(
        f"{r.system} {r.joint_updates} / {r.jacobian_updates} (paper "
        f"{_pair(PAPER_TABLE2[r.system])}: {_pct(r.joint_rel_diff)}, {_pct(r.jacobian_rel_diff)})"
        for r in t2.itertuples())
    lines += ["", "## Table 2 — controllable h\n", markdown_table(t2.drop(columns=["status"])), "",
              text.capitalize() + " — " + ("both rows within 2 %." if within
                                           else "NOT all within 2 %.")
              + "  Read the calibration section before trusting the closeness: these counts are "
              "very sensitive to the open parameters.", ""]
    return "\n".join(lines)


def _figures_section(t3: pd.DataFrame, tol: float) -> str:
    out = ["## Table 3 and Figures 4–7\n", markdown_table(t3), ""]
    for r in t3.itertuples():
        out.append(
            f"- `{r.figure}` ({r.system}, {r.h} h): ends {r.final_error_m * 1e3:.1f} mm from the "
            f"target (stop threshold {tol * 1e3:g} mm); largest distance from the straight line "
            f"{r.max_deviation_iterates_m * 1e3:.2f} mm at the iterates, "
            f"{r.max_deviation_path_m * 1e3:.2f} mm along the joint-space path.")
    out.append("")
    for r in t3.itertuples():
        out.append(f"![{r.figure}]({r.figure})")
    out += ["", "Convergence of the four runs (error and h per joint update):", "",
            "![convergence](convergence.png)", ""]
    return "\n".join(out)


def _readings_summary(rd: pd.DataFrame) -> str:
    pj, pJ = PAPER_TABLE2["known"]
    ranked = rd.sort_values("best_max_rel_diff").reset_index(drop=True)
    label = [f"`{r.on_leave}/{r.orbit_test}/{r.h_reset}`" for r in ranked.itertuples()]
    n_close = int((ranked.best_max_rel_diff <= 0.02).sum())
    text = (f"Within 2 % of {pj} / {pJ} at their best orbit_tol: "
            + (", ".join(label[:n_close]) if n_close else "none"))
    if n_close < len(ranked):
        text += (f"; the next closest is {label[n_close]} "
                 f"({100 * ranked.best_max_rel_diff.iloc[n_close]:.0f} % off)")
    text += ("; h_increment was calibrated for the default reading, so the others may do "
             "better at another increment.")
    local = ranked[ranked.orbit_test != "line"]
    if len(local):
        jmax = max(int(x.split("-")[1]) for x in local.jacobian_updates_range)
        text += (f"  Readings that measure the orbit locally (from the last renewal point, or "
                 f"against the held J's prediction) renew J at most {jmax} times over the whole "
                 f"range" + (f", far from the paper's {pJ}: its count points to an orbit measured "
                             "against the fixed start-target line." if jmax < 0.5 * pJ else "."))
    return text


def _renewal_story(res: methods.IKResult, orbit_tol: float) -> str:
    """How the controllable run spends its Jacobian updates, read off its trace."""
    renewed = res.trace_renewed[1:]
    if not renewed.any():
        return "the run never renews J"
    first = int(np.argmax(renewed)) + 1
    runs, cur = [], 0
    for flag in renewed:
        cur = cur + 1 if flag else 0
        runs.append(cur)
    longest = max(runs)
    back_to_back = int(np.sum(renewed[1:] & renewed[:-1]))
    return (f"in `fig6.png` the first Jacobian is held for {first} steps; then the end point is "
            f"beyond the {orbit_tol * 1e3:.1f} mm band and J is renewed at up to {longest} "
            f"consecutive steps; {back_to_back} of the {int(renewed.sum())} renewals follow a "
            "renewal directly")


def _calibration_section(tables: dict[str, Any], cfg: dict[str, Any], runs: dict) -> str:
    full = controllable_params(cfg)
    chosen = (full["h_increment"], full["orbit_tol"])
    pj, pJ = PAPER_TABLE2["known"]
    span = max(abs(v) for v in cfg["calibration"]["perturbations"])
    sr = tables["calibration_stop_rule"]
    hits = sr[sr.reproduces_paper]
    grid = tables["calibration_grid"]
    sens = tables["calibration_sensitivity"]
    rd = tables["calibration_readings"]
    n_ok = int(grid.within_2pct.sum())
    orbit_step = cfg["calibration"]["orbit_tol_step"]
    jumps = (grid.sort_values(["h_increment", "orbit_tol_m"]).groupby("h_increment")
             .jacobian_updates.apply(lambda v: (v.diff().abs() / v.shift()).dropna())
             .reset_index(drop=True))
    kn = sens[sens.parameter == "orbit_tol"]
    default = grid[(grid.h_increment == chosen[0]) & np.isclose(grid.orbit_tol_m, chosen[1])]
    in_grid = bool(len(default)) and bool(default.within_2pct.iloc[0])
    lines = [
        "## Calibration and sensitivity\n",
        f"**Stop rule (Table 1, known).** Readings that give exactly {PAPER_TABLE1['known'][0]} "
        "joint updates: "
        + (", ".join(f"{r.norm}-norm, {r.stop_test}, tol {r.tol_m:g} m" for r in hits.itertuples())
           or "none") + f" (of {len(sr)} tried):",
        "",
        markdown_table(sr),
        f"**Controllable h (Table 2).** Over the grid of {len(grid)} (h_increment × orbit_tol) "
        f"points, {n_ok} ({100 * n_ok / len(grid):.1f} %) give both known counts within 2 % of "
        f"{pj} / {pJ}; joint updates range {grid.joint_updates.min()}–{grid.joint_updates.max()} "
        f"and Jacobian updates {grid.jacobian_updates.min()}–{grid.jacobian_updates.max()}.  "
        f"The default (h_increment = {chosen[0]:g}, orbit_tol = {chosen[1]:g} m, the star) "
        + ("is one of them" if in_grid else "is not one of them") + ".  "
        "The counts are a saw-tooth in both parameters (between neighbouring orbit_tol cells, "
        f"{orbit_step:g} m apart, the known Jacobian updates change by "
        f"{100 * jumps.median():.0f} % at the median and up to {100 * jumps.max():.0f} %): a "
        "small change decides whether an early renewal happens, and that changes the rest of "
        "the run ("
        + _renewal_story(runs["known", "controllable"].result, chosen[1]) + ").  "
        f"The paper's numbers are consistent with this reading at h growing by "
        f"{chosen[0] / full['h_min']:.2f} h_min per kept step and an orbit band of "
        f"{chosen[1] * 1e3:.1f} mm, but they cannot pin the two parameters down more finely "
        "than the map shows.",
        "",
        "![calibration](calibration.png)",
        "",
        "Sensitivity of the calibrated point (relative change of one parameter):",
        "",
        markdown_table(sens),
        f"Over ±{100 * span:g} % of orbit_tol the known joint updates span "
        f"{kn.known_joint_updates.min()}–{kn.known_joint_updates.max()} and the Jacobian updates "
        f"{kn.known_jacobian_updates.min()}–{kn.known_jacobian_updates.max()}.",
        "",
        f"**Other readings of STEP 2–3** at h_increment = {chosen[0]:g}, each over "
        f"{len(READING_TOLS) + 1} values of orbit_tol in [{READING_TOLS[0]:g}, "
        f"{READING_TOLS[-1]:g}] m (the default's included). "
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
    both = pd.concat([comp[comp.system == "known"].assign(parameter="default", value=np.nan)]
                     + ([pareto] if len(pareto) else []), ignore_index=True)
    good = both[(both.status == "converged") & (both.max_path_deviation <= ref * (1 + 1e-9))]
    lines.append(
        f"**Goal** (issue 3): at a largest path deviation no worse than the calibrated "
        f"controllable-h run ({ref * 1e3:.2f} mm), reach the target with ≤ {GOAL_JOINT} joint "
        f"updates and ≤ {GOAL_JACOBIAN} Jacobian updates on the known system.")
    if len(good):
        good = good.drop_duplicates(["method", "joint_updates", "jacobian_updates",
                                     "max_path_deviation"])   # a sweep point = the default
        best = good.sort_values(["jacobian_updates", "joint_updates"]).iloc[0]
        met = good[(good.joint_updates <= GOAL_JOINT) & (good.jacobian_updates <= GOAL_JACOBIAN)]
        setting = "" if best.parameter == "default" else f" ({best.parameter} = {best.value:g})"
        lines.append(
            f"Fewest Jacobian updates within that deviation: `{best.method}`{setting} with "
            f"{best.joint_updates} joint / {best.jacobian_updates} Jacobian updates at "
            f"{best.max_path_deviation * 1e3:.2f} mm.  "
            + (f"{len(met)} distinct run(s) meet the goal: " + ", ".join(
                f"`{r.method}`" + ("" if r.parameter == "default" else f" ({r.parameter} = {r.value:g})")
                + f" {r.joint_updates} / {r.jacobian_updates} at {r.max_path_deviation * 1e3:.2f} mm"
                for r in met.itertuples()) + "." if len(met) else "No run meets the goal yet."))
    for kind, what in (("unknown", "finite differences at every Jacobian update"),
                       ("broyden", "finite differences once, then secant updates")):
        unk = comp[(comp.system == kind) & (comp.status == "converged")]
        if not len(unk):
            continue
        cheapest = unk.sort_values("observations").iloc[0]
        text = (f"\nOn the `{kind}` system ({what}) the fewest observations are "
                f"`{cheapest.method}`'s {cheapest.observations} (path deviation "
                f"{cheapest.max_path_deviation * 1e3:.0f} mm)")
        within = unk[unk.max_path_deviation <= ref * (1 + 1e-9)].sort_values("observations")
        if len(within):
            b = within.iloc[0]
            text += (f"; within the {ref * 1e3:.2f} mm deviation, `{b.method}` with "
                     f"{b.observations} observations ({b.joint_updates} joint, "
                     f"{b.jacobian_updates} Jacobian, {b.secant_updates} secant updates)")
        lines.append(text + ".")
    return "\n".join(lines) + "\n"


def _arms_section(spec: dict[str, Any], folders: dict[str, Path], out: Path) -> str:
    lines = ["## Real arms: random position targets\n",
             f"Each arm: {spec['targets']} targets, FK of configurations drawn uniformly within "
             f"the joint limits (seed {spec['seed']}); the same random starts for every method, "
             f"up to {spec['restarts']} restarts of at most {spec['max_iter']} joint updates; "
             f"success is judged by the study (independent FK error < {spec['tol']:g} m, q within "
             "the limits).  The peers in the list (pink; the Robotics Toolbox's C++ ik_LM as "
             "`rtb-lm`) run, when installed, in the same process on the same targets.  Larger "
             "sweeps: `python -m study sweep`; the median-time ratio to ik_LM: "
             "`python -m study bench`.", ""]
    for arm, folder in folders.items():
        rel = folder.relative_to(out)
        summary = pd.read_csv(folder / "summary.csv")
        missing = [m for m in spec["methods"] if m not in set(summary.method)]
        table = pd.DataFrame({
            "method": summary.method,
            "success [%]": (100 * summary.success_rate).round(1),
            "joint updates (median)": summary.joint_updates_median,
            "Jacobian updates (median)": summary.jacobian_updates_median,
            "time per solve, median [ms]": (1e3 * summary.wall_time_s_median).round(3),
            "p95 [ms]": (1e3 * summary.wall_time_s_p95).round(3),
            "limit violations": summary.limit_violations,
        })
        lines += [f"### {arm}\n", markdown_table(table), ""]
        if missing:
            lines += [f"Not run here: {', '.join(f'`{m}`' for m in missing)} (why: "
                      f"[{rel}/summary.md]({rel}/summary.md)).", ""]
        lines += [f"Details: [{rel}/summary.md]({rel}/summary.md), "
                  f"![success]({rel}/success_vs_budget.png) ![time]({rel}/wall_time.png)", ""]
    return "\n".join(lines)


def _headline(tables: dict[str, Any], runs: dict) -> str:
    """The first numbers a visitor wants, each read from a table below."""
    lines = ["## In short\n"]
    for key, paper, title in (("table1", PAPER_TABLE1, "Table 1 (constant h)"),
                              ("table2", PAPER_TABLE2, "Table 2 (controllable h)")):
        rows = "; ".join(f"{r.system} {r.joint_updates} / {r.jacobian_updates} (paper "
                         f"{_pair(paper[r.system])})" for r in tables[key].itertuples())
        lines.append(f"- {title}, joint / Jacobian updates: {rows}.")
    comp = tables["comparison"]
    ref = runs["known", "controllable"].path_deviation
    known = comp[(comp.system == "known") & (comp.status == "converged")
                 & (comp.max_path_deviation <= ref * (1 + 1e-9))]
    if len(known):
        b = known.sort_values(["jacobian_updates", "joint_updates"]).iloc[0]
        lines.append(f"- Straight to the target (deviation ≤ {ref * 1e3:.2f} mm, the paper's "
                     f"controllable h) with the fewest Jacobian updates: `{b.method}`, "
                     f"{b.joint_updates} joint / {b.jacobian_updates} Jacobian updates at "
                     f"{b.max_path_deviation * 1e3:.2f} mm.")
    return "\n".join(lines) + "\n"


def write_index(out: Path, cfg: dict[str, Any], sc: Scenario, runs: dict,
                tables: dict[str, Any], timings: dict[str, float], calibrated: bool,
                written: list[Path]) -> Path:
    """Write ``out/index.md``; ``written`` are the files this run wrote (they are linked)."""
    r0 = runs["known", "constant"].result.trace_r[0]
    parts = [
        "# ikreform — the paper reproduced, reformulated and measured\n",
        "Generated by `python -m study run` on the embedded default config "
        "(`study/default.toml`); regenerate, never edit.  Paper: *Control Dynamics for Redundant "
        "Manipulator in Three-Dimensional Space* (position IK, pseudo-inverse Newton, "
        "controllable step coefficient h, known and unknown systems).\n",
        "Files: " + ", ".join(f"[{p.name}]({p.name})" for p in sorted(written)
                              if p.suffix == ".md" and p.parent == out) + ".\n",
        tables.get("suite_section", ""),  # study/suite_report.py: the evaluation split leads
        _headline(tables, runs),
        _interpretation(cfg, sc, r0),
        _table_section(tables["table1"], tables["table2"], tables.get("calibration_probe"),
                       constant_h(cfg)),
        _figures_section(tables["table3"], sc.tol),
    ]
    if calibrated:
        parts.append(_calibration_section(tables, cfg, runs))
    parts.append(_comparison_section(tables, runs))
    if "arms" in tables:
        parts.append(_arms_section(cfg["arms"], tables["arms"], out))
    parts.append("## Run time\n\n" + "\n".join(
        f"- {k}: {v:.1f} s" for k, v in timings.items()) + "\n")
    path = out / "index.md"
    path.write_text("\n".join(parts))
    return path
