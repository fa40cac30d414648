"""reports/index.md: every table and figure, with the interpretation that produced them.

All numbers in the page are read from the tables the study has just computed, and the page
mentions only what this run computed.

The page is assembled from an ordered list of slots, :data:`SLOTS`.  Each slot holds one
renderer ``render(ctx: IndexContext) -> str | None``; a renderer returns None (or "") when
its stage did not run (its tables are not in ``ctx.tables``), and the slot is left out.
A stage added to ``python -m study run`` plugs its section in with one call::

    from study.index import register_section
    register_section("suite", suite_section)       # the slot right after the title
    register_section("robustness", robustness_section)

The slots ``suite`` (evaluation-split results: it leads the page) and ``robustness`` are
empty until a stage registers them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

import methods

from .calibration import READING_TOLS
from .config import method_params
from .paper import PAPER_TABLE1, PAPER_TABLE2, is_paper_scenario
from .provenance import config_diff, config_hash
from .report import markdown_table
from .scenario import Scenario
from .sweep_report import P95_MIN_TARGETS

GOAL_JOINT, GOAL_JACOBIAN = 48, 5

#: the slots of index.md, in page order
SLOTS = ("title", "suite", "headline", "guide", "config", "interpretation", "paper_tables",
         "paper_figures", "calibration", "comparison", "robustness", "arms", "run_time")


@dataclass
class IndexContext:
    """Everything a section may read: the run's config, scenario, tables and files."""

    out: Path
    cfg: dict[str, Any]
    default_cfg: dict[str, Any]
    source: str                      # "the embedded default config" or the user's file
    sc: Scenario
    runs: dict                       # (system, mode) -> study.paper.PaperRun
    tables: dict[str, Any]
    timings: dict[str, float]
    written: list[Path] = field(default_factory=list)

    @property
    def paper(self) -> bool:
        """The scenario is the paper's Section 4: compare with its tables."""
        return is_paper_scenario(self.cfg)

    @property
    def calibrated(self) -> bool:
        return "calibration_grid" in self.tables

    def wrote(self, name: str) -> bool:
        return any(p.name == name for p in self.written)


Renderer = Callable[[IndexContext], "str | None"]
_SECTIONS: dict[str, Renderer] = {}


def register_section(slot: str, render: Renderer) -> None:
    """Put ``render`` in ``slot`` of index.md (one of :data:`SLOTS`); replaces what was there."""
    if slot not in SLOTS:
        raise ValueError(f"index slot {slot!r} is not one of {list(SLOTS)}")
    _SECTIONS[slot] = render


def render_index(ctx: IndexContext) -> str:
    parts = []
    for slot in SLOTS:
        render = _SECTIONS.get(slot)
        text = render(ctx) if render else None
        if text:
            parts.append(text.rstrip() + "\n")
    return "\n".join(parts)


def write_index(ctx: IndexContext) -> Path:
    """Write ``ctx.out/index.md``; returns its path."""
    path = ctx.out / "index.md"
    path.write_text(render_index(ctx))
    return path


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


def _ref_deviation(ctx: IndexContext) -> float:
    return ctx.runs["known", "controllable"].path_deviation


def _ref_name(ctx: IndexContext) -> str:
    return "our controllable-h run of Table 2" if ctx.paper else "the controllable-h run"


# ----------------------------------------------------------------------------- sections
def title_section(ctx: IndexContext) -> str:
    diff = _relevant_diff(ctx)
    md = [p.name for p in sorted(ctx.written) if p.suffix == ".md" and p.parent == ctx.out]
    paper = ("Paper: *Control Dynamics for Redundant Manipulator in Three-Dimensional Space* "
             "(position IK, pseudo-inverse Newton, controllable step coefficient h, known and "
             "unknown systems)" + ("; this run is on its Section 4 scenario." if ctx.paper else
                                   "; this run is on another scenario, so nothing below is "
                                   "compared with the paper's numbers."))
    return "\n".join([
        "# ikreform — the paper reproduced, reformulated and measured\n" if ctx.paper else
        "# ikreform — the paper's methods and every other method on a custom scenario\n",
        f"Generated by `python -m study run` on {ctx.source}; config sha256 "
        f"`{config_hash(ctx.cfg)}`, resolved copy [config.toml](config.toml), "
        + ("identical to the embedded default" if not diff else
           f"{len(diff)} key(s) differ from the embedded default, listed under "
           "[Configuration](#configuration)") + ".  Regenerate, never edit.  " + paper + "\n",
        "Files: " + ", ".join(f"[{n}]({n})" for n in md) + ".\n",
    ])


def headline_section(ctx: IndexContext) -> str:
    """The first numbers a visitor wants, each read from a table below."""
    t = ctx.tables
    lines = ["## In short\n"]
    for key, paper, title in (("table1", PAPER_TABLE1, "Table 1 (constant h)"),
                              ("table2", PAPER_TABLE2, "Table 2 (controllable h)")):
        rows = "; ".join(f"{r.system} {r.joint_updates} / {r.jacobian_updates}"
                         + (f" (paper {_pair(paper[r.system])})" if ctx.paper else "")
                         for r in t[key].itertuples())
        what = title if ctx.paper else title.split(" (")[1].rstrip(")").capitalize() + " run"
        lines.append(f"- {what}, joint / Jacobian updates: {rows}.")
    comp = t.get("comparison")
    if comp is not None:
        ref = _ref_deviation(ctx)
        known = comp[(comp.system == "known") & (comp.status == "converged")
                     & (comp.max_path_deviation <= ref * (1 + 1e-9))]
        if len(known):
            b = known.sort_values(["jacobian_updates", "joint_updates"]).iloc[0]
            lines.append(f"- Straight to the target (deviation ≤ {ref * 1e3:.2f} mm, "
                         f"{_ref_name(ctx)}) with the fewest Jacobian updates: `{b.method}`, "
                         f"{b.joint_updates} joint / {b.jacobian_updates} Jacobian updates at "
                         f"{b.max_path_deviation * 1e3:.2f} mm.")
    if "arms" in t:
        lines.append("- Real arms: " + _arms_overall(ctx)[0])
    return "\n".join(lines)


def _stage_of(key: str) -> str:
    return {"calibration": "calibration", "arms": "arms"}.get(key.split(".")[0], "")


def _relevant_diff(ctx: IndexContext) -> list[tuple[str, Any, Any]]:
    """Differences from the default in the parts of the config this run used."""
    ran = {"calibration": ctx.calibrated, "arms": "arms" in ctx.tables}
    return [d for d in config_diff(ctx.cfg, ctx.default_cfg)
            if ran.get(_stage_of(d[0]), True)]


def config_section(ctx: IndexContext) -> str:
    s = ctx.cfg["scenario"]
    lines = ["## Configuration\n",
             f"Scenario: arm `{s['arm']}`, start Θ0 = [{', '.join(f'{v:g}' for v in s['q0_deg'])}]°, "
             f"target r_d = [{', '.join(f'{v:g}' for v in s['target'])}] m, stop when "
             f"‖f‖ ({s['norm']}-norm) < {s['tol']:g} m, `stop_test = \"{s['stop_test']}\"`, at most "
             f"{s['max_iter']} joint updates.  The whole resolved config is "
             f"[config.toml](config.toml) (sha256 `{config_hash(ctx.cfg)}`); "
             "`python -m study run --config config.toml` reruns it.", ""]
    diff = _relevant_diff(ctx)
    if diff:
        lines += ["Keys that differ from the embedded default (`study/default.toml`):", "",
                  "| key | this run | default |", "| --- | --- | --- |"]
        lines += [f"| `{k}` | `{v!r}` | `{d!r}` |" for k, v, d in diff]
    else:
        lines.append("Every key has its default value (`study/default.toml`).")
    return "\n".join(lines)


def interpretation_section(ctx: IndexContext) -> str:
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


def paper_tables_section(ctx: IndexContext) -> str:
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


def paper_figures_section(ctx: IndexContext) -> str:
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


def calibration_section(ctx: IndexContext) -> str | None:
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
    from .figures import CAL_CLIP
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


def comparison_section(ctx: IndexContext) -> str | None:
    if "comparison" not in ctx.tables:
        return None
    comp = ctx.tables["comparison"]
    pareto = ctx.tables.get("pareto", pd.DataFrame())
    ref = _ref_deviation(ctx)
    scen = "the paper's scenario" if ctx.paper else "this scenario"
    lines = [f"## Every method on {scen}\n",
             "Same arm, start, target and stop rule for every method; counts follow the "
             "project's counting convention (`docs/DESIGN.md`).  `max_path_deviation` samples "
             "the forward kinematics along each joint-space segment between iterates (refined "
             "until stable to 1 %); `max_iterate_deviation` only at the iterates.  Wall times "
             "vary from run to run; every other number is reproducible.", "",
             markdown_table(comp.drop(columns=["message"])), ""]
    if ctx.wrote("comparison_orbits.png"):
        lines += ["Left: the orbits in 3D; right: each orbit's distance from the straight line "
                  "in millimetres against progress along it.", "",
                  "![orbits](comparison_orbits.png)", ""]
    if len(pareto) and ctx.wrote("pareto.png"):
        lines += ["![pareto](pareto.png)", ""]
    both = pd.concat([comp[comp.system == "known"].assign(parameter="default", value=np.nan)]
                     + ([pareto] if len(pareto) else []), ignore_index=True)
    good = both[(both.status == "converged") & (both.max_path_deviation <= ref * (1 + 1e-9))]
    lines.append(
        f"**Goal**: at a largest path deviation no worse than {_ref_name(ctx)} "
        f"({ref * 1e3:.2f} mm), reach the target with ≤ {GOAL_JOINT} joint "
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
                for r in met.itertuples()) + "." if len(met) else "No run meets the goal."))
    else:
        lines.append("No converged run stays within that deviation.")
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
    return "\n".join(lines)


# ----------------------------------------------------------------------------- real arms
def arm_table(folder: Path) -> tuple[pd.DataFrame, int]:
    """One arm's table (from its summary.csv and sweep.csv) and the number of targets.

    Below :data:`P95_MIN_TARGETS` targets the time spread is the slowest solve, not a p95."""
    summary = pd.read_csv(folder / "summary.csv")
    n = int(summary.targets.max())
    table = pd.DataFrame({
        "method": summary.method,
        "solved": [f"{int(round(r.success_rate * r.targets))}/{r.targets}"
                   for r in summary.itertuples()],
        "success [%]": (100 * summary.success_rate).round(1),
        "joint updates (median)": summary.joint_updates_median,
        "Jacobian updates (median)": summary.jacobian_updates_median,
        "time per solve, median [ms]": (1e3 * summary.wall_time_s_median).round(3),
    })
    if n >= P95_MIN_TARGETS:
        table["p95 [ms]"] = (1e3 * summary.wall_time_s_p95).round(3)
    else:
        table["slowest [ms]"] = (1e3 * summary.wall_time_s_max).round(3)
    table["limit violations"] = summary.limit_violations
    return table, n


def _external(label: str) -> bool:
    try:
        return methods.entry(label.partition(":")[0]).external
    except methods.MethodError:
        return True


def _arm_verdict(arm: str, table: pd.DataFrame, ref: str = "rtb-lm"
                 ) -> tuple[str, str | None, tuple[str, float] | None]:
    """A sentence computed from one arm's table, the fastest method among those with the best
    success rate (None unless that rate is 100 %), and the fastest of ikreform's own methods
    with its median time relative to that fastest method."""
    med = "time per solve, median [ms]"
    best_rate = table["success [%]"].max()
    top = table[table["success [%]"] == best_rate]
    fastest = top.sort_values(med).iloc[0]
    failing = table[table["success [%]"] < 100]
    text = (f"**Verdict ({arm}).** {len(top)} of {len(table)} methods solve "
            f"{best_rate:g} % of the targets; among them `{fastest.method}` has the lowest median "
            f"time ({fastest[med]:g} ms)")
    refs = table[table.method == ref]
    if len(refs) and fastest.method != ref:
        r = float(refs[med].iloc[0])
        text += f", {fastest[med] / r:.2f}× `{ref}`'s {r:g} ms"
    own = top[[not _external(m) for m in top.method]]
    ours = None
    if len(own):
        o = own.sort_values(med).iloc[0]
        ours = (str(o.method), float(o[med] / fastest[med]))
        if o.method != fastest.method:
            text += (f"; the fastest of ikreform's own methods is `{o.method}` at {o[med]:g} ms, "
                     f"{ours[1]:.2f}× that")
    fewest = table.sort_values("joint updates (median)").iloc[0]
    text += (f"; the fewest joint updates at the median are `{fewest.method}`'s "
             f"{fewest['joint updates (median)']:g}")
    if len(failing):
        text += "; below 100 %: " + ", ".join(
            f"`{m}` {v:g} %" for m, v in zip(failing.method, failing["success [%]"]))
    viol = table[table["limit violations"] > 0]
    if len(viol):
        text += "; limit violations: " + ", ".join(f"`{m}`" for m in viol.method)
    return text + ".", (fastest.method if best_rate == 100 else None), ours


def _arms_overall(ctx: IndexContext) -> tuple[str, list[str]]:
    folders = ctx.tables["arms"]
    winners, verdicts, ours = [], [], []
    for arm, folder in folders.items():
        table, _ = arm_table(folder)
        v, w, o = _arm_verdict(arm, table)
        verdicts.append(v)
        winners.append(w)
        if o:
            ours.append(o)
    counts = pd.Series([w for w in winners if w]).value_counts()
    n = len(folders)
    if len(counts):
        text = ("the fastest method at the median among those solving every target is "
                + "; ".join(f"`{m}` on {k} of {n} arm(s)" for m, k in counts.items()) + ".")
    else:
        text = f"no method solves every target on any of the {n} arm(s)."
    if ours:
        own = pd.Series([m for m, _ in ours]).value_counts()
        ratios = [r for _, r in ours]
        text += ("  The fastest of ikreform's own methods among the best-solving: "
                 + "; ".join(f"`{m}` on {k} arm(s)" for m, k in own.items())
                 + (" (the fastest method there)." if max(ratios) <= 1.0 else
                    f", at {min(ratios):.2f}–{max(ratios):.2f}× the fastest method's median time."))
    return text, verdicts


def _default_note(specs: list[str]) -> str:
    """What the rows of :func:`methods.solve`'s default method are, when the sweeps ran them."""
    from methods.solve import DEFAULT_METHOD

    from .sweep import ONE_CALL

    one = DEFAULT_METHOD + ONE_CALL
    if one not in specs and DEFAULT_METHOD not in specs:
        return (f"  `methods.solve`'s default, `{DEFAULT_METHOD}`, is not in this run's list "
                "(`[arms] methods`).")
    text = f"  `{DEFAULT_METHOD}` is what `methods.solve` runs by default (compiled, numba)"
    if one in specs:
        text += (f"; `{one}` calls it as a user does, `methods.solve(arm, target, q0=..., "
                 "restarts=0, ...)` per attempt (the one-call fast path the bench times)")
    if DEFAULT_METHOD in specs:
        text += f"; `{DEFAULT_METHOD}` calls the registered method, as every other row is called"
    return text + "."


def arms_section(ctx: IndexContext) -> str | None:
    if "arms" not in ctx.tables:
        return None
    spec, folders = ctx.cfg["arms"], ctx.tables["arms"]
    lines = ["## Real arms: random position targets\n",
             f"Each arm: {spec['targets']} targets, FK of configurations drawn uniformly within "
             f"the joint limits (seed {spec['seed']}); the same random starts for every method, "
             f"up to {spec['restarts']} restarts of at most {spec['max_iter']} joint updates; "
             f"success is judged by the study (independent FK error < {spec['tol']:g} m, q within "
             "the limits).  The peers in the list (pink; the Robotics Toolbox's C++ ik_LM as "
             "`rtb-lm`) run, when installed, in the same process on the same targets."
             + (f"  With {spec['targets']} targets a 95th percentile is close to the slowest "
                "solve, so the tables show the median and the slowest solve."
                if spec["targets"] < P95_MIN_TARGETS else "")
             + "  Larger sweeps: `python -m study sweep`; the median-time ratio to ik_LM: "
             "`python -m study bench`." + _default_note(spec["methods"]), ""]
    overall, verdicts = _arms_overall(ctx)
    for (arm, folder), verdict in zip(folders.items(), verdicts):
        rel = folder.relative_to(ctx.out)
        table, _ = arm_table(folder)
        summary = pd.read_csv(folder / "summary.csv")
        missing = [m for m in spec["methods"] if m not in set(summary.method)]
        lines += [f"### {arm}\n", markdown_table(table), ""]
        if missing:
            lines += [f"Not run here: {', '.join(f'`{m}`' for m in missing)} (why: "
                      f"[{rel}/summary.md]({rel}/summary.md)).", ""]
        lines += [f"Details: [{rel}/summary.md]({rel}/summary.md), "
                  f"![success]({rel}/success_vs_budget.png) ![time]({rel}/wall_time.png)", "",
                  verdict, ""]
    lines.append(f"**Verdict over the {len(folders)} arm(s).** " + overall[0].upper() + overall[1:]
                 + "  Times on a busy machine drift; counts and success rates do not.")
    return "\n".join(lines)


def run_time_section(ctx: IndexContext) -> str:
    return "## Run time\n\n" + "\n".join(f"- {k}: {v:.1f} s" for k, v in ctx.timings.items())


for _slot, _render in (("title", title_section), ("headline", headline_section),
                       ("config", config_section), ("interpretation", interpretation_section),
                       ("paper_tables", paper_tables_section),
                       ("paper_figures", paper_figures_section),
                       ("calibration", calibration_section), ("comparison", comparison_section),
                       ("arms", arms_section), ("run_time", run_time_section)):
    register_section(_slot, _render)


def suite_section(ctx: IndexContext) -> str | None:
    """The evaluation-split results of the scenario suites (study/suite_report.py)."""
    return ctx.tables.get("suite_section") or None


register_section("suite", suite_section)
