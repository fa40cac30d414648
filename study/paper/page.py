"""index.md's sections on the paper: how the run reads it, Tables 1-3, Figures 4-7, and the
calibration of its open parameters (:mod:`study.paper.calibration`)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

import methods
from study.index import IndexContext
from study.report import markdown_table

from . import PAPER_TABLE1, PAPER_TABLE2, constant_h, controllable_params
from .calibration import READING_TOLS

# ----------------------------------------------------------------------------- helpers
def _pct(x: float) -> str:
    return f"{100 * x:+.1f} %"


def _pair(t: tuple[int, int]) -> str:
    return f"{t[0]} / {t[1]}"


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


def ref_deviation(ctx: IndexContext) -> float:
    return ctx.runs["known", "controllable"].path_deviation


def ref_name(ctx: IndexContext) -> str:
    return "our controllable-h run of Table 2" if ctx.paper else "the controllable-h run"



def interpretation(ctx: IndexContext) -> str:
    cfg, sc = ctx.cfg, ctx.sc
    r0 = ctx.runs["known", "constant"].result.trace_r[0]
    p = controllable_params(cfg)
    u = cfg["unknown"]
    q0 = ", ".join(f"{v:g}°" for v in cfg["scenario"]["q0_deg"])
    growth = GROWTH[p["h_growth"]].format(inc=p["h_increment"], fac=p["h_factor"])
    cal = ctx.calibrated
    if sc.arm_name == "paper":
        arm = (
            "Section 4's arm as URDF (`models/urdf/paper_arm.urdf`), loaded by Pinocchio with\n"
            "   mimic joints: link 2's azimuth θ2+θ4 is about the world vertical, which a plain "
            "serial chain\n   cannot express; two mimic joints of θ1 (multipliers −1, +1) level "
            "the elbow frame before θ4\n   and re-tilt it after.  The paper prints `sin(θ1+θ2)` "
            "in z; only `sin(θ1+θ3)` gives its start\n   point [2.59, 3.14, 4.10] (the URDF "
            f"gives [{', '.join(f'{v:.4f}' for v in r0)}] from\n   Θ0 = [{q0}]), so that is used."
            "  Joint limits are not used (the paper has none).")
    else:
        arm = (f"`{sc.arm_name}` ({sc.arm.dof} joints, `{sc.arm.source}`); the start "
               f"Θ0 = [{q0}] gives r_0 = [{', '.join(f'{v:.4f}' for v in r0)}] m.  Joint limits "
               "are not used.")
    items = [
        f"1. **Arm.** {arm}",
        "2. **Sign.** The paper's J = ∂f/∂Θ with f = r_d − g(Θ) (eq. 5, 8) is −∂g/∂Θ; eq. 13 "
        "is then\n   Θ ← Θ + h (∂g/∂Θ)⁺ f with the right pseudo-inverse of eq. 12.",
        f"3. **Stop rule (STEP 4's \"evaluation function\").** ‖f‖ in the `{sc.norm}`-norm below\n"
        f"   `tol = {sc.tol:g}` m, tested with convention `stop_test = \"{sc.stop_test}\"` "
        "(\"after_step\":\n   the loop computes f, takes the step computed from it, then tests "
        "that f, as a plain\n   `f = r_d − g(Θ); step; if ‖f‖ < tol: break` does; "
        "\"before_step\" tests before stepping)."
        + ("\n   The calibration below shows which readings reproduce Table 1." if cal else ""),
        "4. **Counting** (the project's convention, `docs/DESIGN.md`).  A joint update is every "
        "change of Θ;\n   a Jacobian update is every Jacobian computed or estimated, the first "
        "included; observations\n   count every g(Θ) evaluation, including the "
        f"n = {sc.arm.dof} probes of each finite-difference Jacobian.",
        f"5. **Unknown system (eq. 14–18).** Differences with displacement Δθ = `{u['probe']:g}` "
        f"rad\n   (`scheme = \"{u['scheme']}\"`), one probe per joint from the current Θ.",
        f"6. **Controllable h (STEP 1–4).** STEP 1: J at the start, h = h_min = {p['h_min']:g}.\n"
        f"   STEP 2: after every step whose end point stays on the target orbit, keep J and "
        f"{growth}, up\n   to h_max = {p['h_max']:g}.  STEP 3: the end point \"leaves the "
        f"target orbit\" when it is\n   farther than `orbit_tol = {p['orbit_tol']:g}` m "
        f"{ORBIT[p['orbit_test']]}\n   (`orbit_test = \"{p['orbit_test']}\"`); then J is renewed "
        f"and h \"returns to its former value\",\n   {RESET[p['h_reset']]} "
        f"(`h_reset = \"{p['h_reset']}\"`).  {ON_LEAVE[p['on_leave']]}  The other\n   readings "
        "are parameters too" + (", and the calibration shows what they give." if cal else "."),
    ]
    if ctx.paper:
        items.append(
            "7. **Table 3 vs the captions.** The paper's Table 3 maps Fig. 4 → known/constant, "
            "5 →\n   unknown/constant, 6 → known/controllable, 7 → unknown/controllable, while "
            "the printed figure\n   captions say 4 unknown/controllable, 5 known/constant, "
            "6 unknown/constant, 7 known/controllable.\n   Table 3 is followed here; "
            "`table3.md` lists both.")
    return ("## Interpretation used\n\nThe paper leaves several things open; each is a named "
            "parameter (config `study/default.toml`,\nmethod parameters in `methods/`), and the "
            "values below are the ones this page was made with.\n\n" + "\n".join(items))


def _probe_text(ctx: IndexContext, k1: Any) -> str:
    probe = ctx.tables["calibration_probe"]
    paper_u = PAPER_TABLE1["unknown"][0]
    fw = probe[probe.scheme == "forward"]
    small = fw[fw.probe_rad.abs() <= 0.01]
    lo, hi = int(small.constant_joint_updates.min()), int(small.constant_joint_updates.max())
    hit = probe[probe.table1_unknown_exact]
    relation = (f"exactly the known row's {k1.joint_updates}" if lo == hi == k1.joint_updates
                else f"within {max(abs(lo - k1.joint_updates), abs(hi - k1.joint_updates))} "
                     f"of the known row's {k1.joint_updates}")
    text = (f"With forward probes |Δθ| ≤ 0.01 rad the constant-h unknown run takes {lo}–{hi} "
            f"updates, {relation}: a small displacement makes the estimate close to the "
            "analytic Jacobian.  ")
    if len(hit):
        text += (f"{_pair(PAPER_TABLE1['unknown'])} appears only at "
                 + ", ".join(f"{r.scheme} Δθ = {r.probe_rad:g} rad ({np.degrees(r.probe_rad):.0f}°)"
                             for r in hit.itertuples())
                 + ", far from a \"minute\" displacement, and there the controllable-h run gives "
                 + ", ".join(f"{r.controllable_joint_updates} / {r.controllable_jacobian_updates}"
                             for r in hit.itertuples())
                 + f" against Table 2's {_pair(PAPER_TABLE2['unknown'])}.  ")
    else:
        text += f"No probe in the sweep gives {paper_u}.  "
    both = probe[probe.gives_paper_unknown_rows]
    text += ("Probes that give both unknown rows (Table 1 exactly, Table 2 within 2 %): "
             + (", ".join(f"{r.scheme} {r.probe_rad:g} rad" for r in both.itertuples())
                if len(both) else "none")
             + " (`calibration_probe.md`, columns `table1_unknown_exact`, "
             "`table2_unknown_within_2pct`, `gives_paper_unknown_rows`).  The default keeps a "
             "minute probe and reports the gap; the paper does not say how its unknown run "
             "differed.")
    return text


def tables(ctx: IndexContext) -> str:
    t1, t2 = ctx.tables["table1"], ctx.tables["table2"]
    h = constant_h(ctx.cfg)
    if not ctx.paper:
        lines = ["## The paper's two methods on this scenario\n",
                 f"Constant h = {h:g} (as Table 1):\n", markdown_table(t1.drop(columns=["status"])),
                 "Controllable h (as Table 2):\n", markdown_table(t2.drop(columns=["status"])),
                 "; ".join(f"{mode} h, {r.system}: {r.joint_updates} / {r.jacobian_updates} "
                           f"({r.status})" for mode, t in (("constant", t1), ("controllable", t2))
                           for r in t.itertuples()) + "."]
        return "\n".join(lines)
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
    if "calibration_probe" in ctx.tables:
        lines.append(_probe_text(ctx, k1))
    within = all(abs(r.joint_rel_diff) <= 0.02 and abs(r.jacobian_rel_diff) <= 0.02
                 for r in t2.itertuples())
    text = "; ".join(
        f"{r.system} {r.joint_updates} / {r.jacobian_updates} (paper "
        f"{_pair(PAPER_TABLE2[r.system])}: {_pct(r.joint_rel_diff)}, {_pct(r.jacobian_rel_diff)})"
        for r in t2.itertuples())
    lines += ["", "## Table 2 — controllable h\n", markdown_table(t2.drop(columns=["status"])), "",
              text.capitalize() + " — " + ("both rows within 2 %." if within
                                           else "NOT all within 2 %.")
              + ("  Read the calibration section before trusting the closeness: these counts "
                 "are very sensitive to the open parameters." if ctx.calibrated else "")]
    return "\n".join(lines)


def figures(ctx: IndexContext) -> str:
    t3, tol = ctx.tables["table3"], ctx.sc.tol
    head = "## Table 3 and Figures 4–7\n" if ctx.paper else "## Figures of the four runs\n"
    out = [head, markdown_table(t3), ""]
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
            "![convergence](convergence.png)"]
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


def calibration(ctx: IndexContext) -> str | None:
    if not ctx.calibrated:
        return None
    tables, cfg, runs = ctx.tables, ctx.cfg, ctx.runs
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
    pct = [(grid[c] - ref) / ref * 100 for c, ref in (("joint_updates", pj),
                                                       ("jacobian_updates", pJ))]
    lo, hi = min(float(v.min()) for v in pct), max(float(v.max()) for v in pct)
    from study.figures import CAL_CLIP
    clip_note = (f"  The map's colour scale is clipped at ±{CAL_CLIP:g} % (arrows on the colour "
                 f"bar); the differences range from {lo:+.0f} % to {hi:+.0f} % "
                 "(`calibration_grid.md` has every cell)."
                 if lo < -CAL_CLIP or hi > CAL_CLIP else "")
    saw = (f"The counts are a saw-tooth in both parameters (between neighbouring orbit_tol cells, "
           f"{orbit_step:g} m apart, the known Jacobian updates change by "
           f"{100 * jumps.median():.0f} % at the median and up to {100 * jumps.max():.0f} %): a "
           "small change decides whether an early renewal happens, and that changes the rest of "
           "the run (" + _renewal_story(runs["known", "controllable"].result, chosen[1]) + ").  "
           if len(jumps) else "")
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
        + ("is one of them" if in_grid else "is not one of them") + ".  " + saw +
        f"The paper's numbers are consistent with this reading at h growing by "
        f"{chosen[0] / full['h_min']:.2f} h_min per kept step and an orbit band of "
        f"{chosen[1] * 1e3:.1f} mm, but they cannot pin the two parameters down more finely "
        "than the map shows." + clip_note,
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
        "The probe displacement of the unknown system (both paper runs; "
        "`table1_unknown_exact`: the constant-h run gives Table 1's unknown row exactly; "
        "`table2_unknown_within_2pct`: the controllable-h run is within 2 % of Table 2's; "
        "`gives_paper_unknown_rows`: both):",
        "",
        markdown_table(tables["calibration_probe"]),
    ]
    return "\n".join(lines)
