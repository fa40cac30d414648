"""The paper's four runs (known/unknown x constant/controllable h) and its Tables 1-3."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pandas as pd

import methods
from methods.path import path_deviation

from study.config import method_params
from study.scenario import Scenario

#: the paper's Tables 1 and 2: (joint updates, Jacobian updates)
PAPER_TABLE1 = {"known": (823, 823), "unknown": (815, 815)}
PAPER_TABLE2 = {"known": (479, 227), "unknown": (482, 233)}

#: Table 3 of the paper: figure -> (system, h mode).  The figure captions printed in the
#: paper disagree with it (Fig. 4 "unknown, controllable", Fig. 5 "known, constant",
#: Fig. 6 "unknown, constant", Fig. 7 "known, controllable"); Table 3 is followed here.
PAPER_TABLE3 = {4: ("known", "constant"), 5: ("unknown", "constant"),
                6: ("known", "controllable"), 7: ("unknown", "controllable")}
CAPTIONS = {4: ("unknown", "controllable"), 5: ("known", "constant"),
            6: ("unknown", "constant"), 7: ("known", "controllable")}

#: the paper's Section 4 scenario: arm, start Theta0 [deg], target r_d [m].  Its Tables 1-3
#: are compared with ours only when the config's scenario is this one.
PAPER_SCENARIO = {"arm": "paper", "q0_deg": (30.0, 45.0, 30.0, 15.0), "target": (2.0, 2.0, 2.0)}


def is_paper_scenario(cfg: dict[str, Any]) -> bool:
    """True when the config's arm, start and target are the paper's Section 4 (the stop rule
    and the method parameters may differ: they are readings of what the paper leaves open)."""
    s = cfg["scenario"]
    return (s["arm"] == PAPER_SCENARIO["arm"]
            and tuple(map(float, s["q0_deg"])) == PAPER_SCENARIO["q0_deg"]
            and tuple(map(float, s["target"])) == PAPER_SCENARIO["target"])


@dataclass
class PaperRun:
    system: str
    mode: str
    result: methods.IKResult
    iterate_deviation: float
    path_deviation: float


def run_paper(scenario: Scenario, cfg: dict[str, Any]) -> dict[tuple[str, str], PaperRun]:
    """The four runs of Section 4, keyed by (system, h mode)."""
    runs = {}
    for mode in ("constant", "controllable"):
        for system in ("known", "unknown"):
            res = scenario.solve_spec(cfg["paper"][mode], system)
            target = scenario.problem().target
            along, at_iterates = path_deviation(scenario.arm.fk, res.trace_q, res.trace_r[0],
                                                target, continuous=scenario.arm.continuous)
            runs[system, mode] = PaperRun(system, mode, res, at_iterates, along)
    return runs


def count_table(runs: dict[tuple[str, str], PaperRun], mode: str,
                with_paper: bool = True) -> pd.DataFrame:
    """Table 1 (mode "constant") or Table 2 ("controllable"): ours beside the paper's
    (``with_paper=False``, for a scenario that is not the paper's: ours only)."""
    paper = PAPER_TABLE1 if mode == "constant" else PAPER_TABLE2
    rows = []
    for system in ("known", "unknown"):
        c = runs[system, mode].result.counts
        row: dict[str, Any] = {"system": system, "joint_updates": c.joint_updates,
                               "jacobian_updates": c.jacobian_updates}
        if with_paper:
            pj, pJ = paper[system]
            row |= {"paper_joint_updates": pj, "paper_jacobian_updates": pJ,
                    "joint_rel_diff": (c.joint_updates - pj) / pj,
                    "jacobian_rel_diff": (c.jacobian_updates - pJ) / pJ}
        row |= {"observations": c.observations, "status": str(runs[system, mode].result.status)}
        rows.append(row)
    return pd.DataFrame(rows)


def figure_table(runs: dict[tuple[str, str], PaperRun], with_paper: bool = True) -> pd.DataFrame:
    """Table 3 as the mapping of figures to runs, with each orbit's straightness (and the
    paper's printed caption when ``with_paper``)."""
    rows = []
    for fig, (system, mode) in PAPER_TABLE3.items():
        run = runs[system, mode]
        res = run.result
        rows.append({
            "figure": f"fig{fig}.png", "system": system, "h": mode,
            "method": res.method,
            **({"caption_in_paper": "%s, %s" % CAPTIONS[fig]} if with_paper else {}),
            "joint_updates": res.counts.joint_updates,
            "jacobian_updates": res.counts.jacobian_updates,
            "final_error_m": res.error,
            "max_deviation_iterates_m": run.iterate_deviation,
            "max_deviation_path_m": run.path_deviation,
        })
    return pd.DataFrame(rows)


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
