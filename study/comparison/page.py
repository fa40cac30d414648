"""index.md's section on every method compared on the scenario (:mod:`study.comparison`)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from study.index import IndexContext
from study.paper.page import ref_deviation, ref_name
from study.report import markdown_table

#: the comparison's goal: at most this many joint and Jacobian updates
GOAL_JOINT, GOAL_JACOBIAN = 48, 5

def render(ctx: IndexContext) -> str | None:
    if "comparison" not in ctx.tables:
        return None
    comp = ctx.tables["comparison"]
    pareto = ctx.tables.get("pareto", pd.DataFrame())
    ref = ref_deviation(ctx)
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
        f"**Goal**: at a largest path deviation no worse than {ref_name(ctx)} "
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
