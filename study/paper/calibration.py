"""Calibration of the parameters the paper leaves open, and the sensitivity of its counts.

Table 1 fixes the stop rule (norm, threshold, counting convention) and probes the unknown
row's finite-difference displacement; Table 2 fixes the two open numbers of STEP 2-3 in the
default reading (h grows by ``h_increment`` per kept step, returns to h_min on renewal,
"leaves the target orbit" = farther than ``orbit_tol`` from the start-target line).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import methods

from study.config import method_params
from study.paper import PAPER_TABLE1, PAPER_TABLE2
from study.progress import NoProgress, Progress
from study.scenario import Scenario
from study.section import Section

REL = 0.02  # "within 2 %"


def within(value: int, paper: int, rel: float = REL) -> bool:
    return abs(value - paper) <= rel * paper


def solve_count(cfg: dict[str, Any]) -> int:
    """How many solves the five calibration tables make (for a progress report)."""
    c = cfg["calibration"]
    return (2 * 2 * len(c["stop_tols"]) + 2 * len(c["probes"]) * 2
            + len(c["h_increments"]) * len(orbit_tols(cfg)) + 2 * len(c["perturbations"]) * 2
            + 2 * 3 * 3 * (len(READING_TOLS) + 1))


def stop_rule_table(sc: Scenario, cfg: dict[str, Any], progress: Progress | None = None
                    ) -> pd.DataFrame:
    """Known-system newton-const counts for each (norm, stop_test, tol) reading."""
    name, params = method_params(cfg["paper"]["constant"])
    paper = PAPER_TABLE1["known"][0]
    rows = []
    for norm in ("2", "inf"):
        for stop_test in ("before_step", "after_step"):
            for tol in cfg["calibration"]["stop_tols"]:
                res = sc.solve(name, params, "known", norm=norm, stop_test=stop_test, tol=tol)
                (progress or NoProgress()).step()
                rows.append({"norm": norm, "stop_test": stop_test, "tol_m": tol,
                             "joint_updates": res.counts.joint_updates,
                             "reproduces_paper": res.counts.joint_updates == paper})
    return pd.DataFrame(rows)


def probe_table(sc: Scenario, cfg: dict[str, Any], progress: Progress | None = None
                ) -> pd.DataFrame:
    """Unknown-system counts of both paper runs against the probe displacement.

    ``table1_unknown_exact``: the constant-h run gives Table 1's unknown row exactly;
    ``table2_unknown_within_2pct``: the controllable-h run is within 2 % of Table 2's unknown
    row; ``gives_paper_unknown_rows``: both at once (one probe for both runs, as the paper has
    one unknown system)."""
    rows = []
    for scheme in ("forward", "central"):
        for d in cfg["calibration"]["probes"]:
            row: dict[str, Any] = {"scheme": scheme, "probe_rad": d}
            for mode, paper in (("constant", PAPER_TABLE1), ("controllable", PAPER_TABLE2)):
                res = sc.solve_spec(cfg["paper"][mode], "unknown",
                                    system_params={"probe": d, "scheme": scheme})
                row[f"{mode}_joint_updates"] = res.counts.joint_updates
                row[f"{mode}_jacobian_updates"] = res.counts.jacobian_updates
                row[f"{mode}_status"] = str(res.status)
                (progress or NoProgress()).step()
            t1 = (row["constant_joint_updates"], row["constant_jacobian_updates"])
            t2j, t2J = PAPER_TABLE2["unknown"]
            row["table1_unknown_exact"] = t1 == PAPER_TABLE1["unknown"]
            row["table2_unknown_within_2pct"] = (within(row["controllable_joint_updates"], t2j)
                                                 and within(row["controllable_jacobian_updates"],
                                                            t2J))
            row["gives_paper_unknown_rows"] = (row["table1_unknown_exact"]
                                               and row["table2_unknown_within_2pct"])
            rows.append(row)
    return pd.DataFrame(rows)


def orbit_tols(cfg: dict[str, Any]) -> np.ndarray:
    c = cfg["calibration"]
    n = int(round((c["orbit_tol_stop"] - c["orbit_tol_start"]) / c["orbit_tol_step"])) + 1
    return np.round(c["orbit_tol_start"] + c["orbit_tol_step"] * np.arange(n), 10)


def table2_grid(sc: Scenario, cfg: dict[str, Any], progress: Progress | None = None
                ) -> pd.DataFrame:
    """Known-system counts of the controllable run over (h_increment x orbit_tol)."""
    name, params = method_params(cfg["paper"]["controllable"])
    pj, pJ = PAPER_TABLE2["known"]
    rows = []
    for inc in cfg["calibration"]["h_increments"]:
        for tol in orbit_tols(cfg):
            p = {**params, "h_increment": float(inc), "orbit_tol": float(tol)}
            res = sc.solve(name, p, "known")
            (progress or NoProgress()).step()
            nq, nj = res.counts.joint_updates, res.counts.jacobian_updates
            rows.append({"h_increment": inc, "orbit_tol_m": tol, "joint_updates": nq,
                         "jacobian_updates": nj, "within_2pct": within(nq, pj) and within(nj, pJ)})
    return pd.DataFrame(rows)


def sensitivity_table(sc: Scenario, cfg: dict[str, Any], progress: Progress | None = None
                      ) -> pd.DataFrame:
    """Counts on both systems when orbit_tol or h_increment moves by a relative amount."""
    name, params = method_params(cfg["paper"]["controllable"])
    full = methods.parameters(name) | params
    rows = []
    for key in ("orbit_tol", "h_increment"):
        base = full[key] if full[key] is not None else full["h_min"]
        for rel in cfg["calibration"]["perturbations"]:
            p = {**params, key: float(base * (1 + rel))}
            row: dict[str, Any] = {"parameter": key, "relative_change": rel, "value": p[key]}
            for system in ("known", "unknown"):
                c = sc.solve(name, p, system).counts
                (progress or NoProgress()).step()
                row[f"{system}_joint_updates"] = c.joint_updates
                row[f"{system}_jacobian_updates"] = c.jacobian_updates
            rows.append(row)
    return pd.DataFrame(rows)


READING_TOLS = np.geomspace(0.001, 0.05, 25)


def readings_table(sc: Scenario, cfg: dict[str, Any], progress: Progress | None = None
                   ) -> pd.DataFrame:
    """Every reading of STEP 2-3 (orbit test x h reset x fate of the leaving step) over a
    range of orbit_tol: the counts it produces and its closest approach to Table 2's known row."""
    name, params = method_params(cfg["paper"]["controllable"])
    pj, pJ = PAPER_TABLE2["known"]
    default_tol = (methods.parameters(name) | params)["orbit_tol"]
    tols = np.union1d(READING_TOLS, [default_tol])
    rows = []
    for on_leave in ("keep", "reject"):
        for test in ("line", "local", "predicted"):
            for reset in ("h_min", "previous", "half"):
                runs = []
                for tol in tols:
                    p = {**params, "orbit_test": test, "h_reset": reset,
                         "orbit_tol": float(tol), "on_leave": on_leave}
                    c = sc.solve(name, p, "known").counts
                    (progress or NoProgress()).step()
                    dist = max(abs(c.joint_updates - pj) / pj,
                               abs(c.jacobian_updates - pJ) / pJ)
                    runs.append((dist, tol, c.joint_updates, c.jacobian_updates))
                best = min(runs)
                ratios = [r[2] / r[3] for r in runs]
                rows.append({
                    "on_leave": on_leave, "orbit_test": test, "h_reset": reset,
                    "joint_updates_range": f"{min(r[2] for r in runs)}-{max(r[2] for r in runs)}",
                    "jacobian_updates_range": f"{min(r[3] for r in runs)}-{max(r[3] for r in runs)}",
                    "joint_per_jacobian_range": f"{min(ratios):.1f}-{max(ratios):.1f}",
                    "best_orbit_tol_m": best[1], "best_joint_updates": best[2],
                    "best_jacobian_updates": best[3], "best_max_rel_diff": best[0],
                })
    return pd.DataFrame(rows)


def task(cfg: dict[str, Any], progress: bool = False, here: bool = True) -> dict[str, Any]:
    """The five calibration tables (a :mod:`study.helper` task)."""
    sc = Scenario.from_config(cfg)
    bar = Progress("calibration", solve_count(cfg), "solves", enabled=progress,
                   live=None if here else False)
    tables = {"calibration_stop_rule": stop_rule_table(sc, cfg, bar),
              "calibration_probe": probe_table(sc, cfg, bar),
              "calibration_grid": table2_grid(sc, cfg, bar),
              "calibration_sensitivity": sensitivity_table(sc, cfg, bar),
              "calibration_readings": readings_table(sc, cfg, bar)}
    bar.close()
    return tables


def section(tables: dict[str, Any], cfg: dict[str, Any], out: Path) -> Section:
    """The calibration tables of :func:`task` into ``out`` (CSV + Markdown) with the map
    calibration.png."""
    from study import figures
    from study.report import write_table

    from . import controllable_params

    t = time.perf_counter()
    written: list[Path] = []
    for key in ("stop_rule", "probe", "grid", "sensitivity", "readings"):
        written += write_table(tables[f"calibration_{key}"], out, f"calibration_{key}")
    p = controllable_params(cfg)
    written.append(figures.calibration_figure(
        tables["calibration_grid"], (p["h_increment"], p["orbit_tol"]),
        PAPER_TABLE2["known"], out / "calibration.png"))
    return Section("calibration", dict(tables), written,
                   {"calibration tables and map": time.perf_counter() - t})
