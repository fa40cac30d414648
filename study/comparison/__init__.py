"""Every registered method on the same work: the paper's scenario, both systems.

The parameter sweeps (Pareto fronts) are computed over the scenario suite instead
(:mod:`study.suites.report`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pandas as pd

import methods
from methods.path import path_deviation

from study.paper import is_paper_scenario as cfg_is_paper
from study.scenario import Scenario
from study.section import Section


def comparison_methods(cfg: dict[str, Any], only: list[str] | None = None) -> list[str]:
    """The methods to compare: ``only`` if given, else the config's list, else every
    registered non-external method except the compiled twins (``kernel-lm``, ``kernel-newton``:
    the same steps as ``lm`` and ``newton-const``, tested equal; ``python -m study bench``
    measures them, and leaving them out spares a fresh checkout their compilation here)."""
    names = only or cfg["comparison"]["methods"] or [
        m for m in methods.available()
        if not methods.entry(m).external and m not in methods.kernel.KERNEL_METHODS
    ]
    for n in names:
        methods.entry(n)  # unknown -> error listing the registered names
    return names


def _row(sc: Scenario, res: methods.IKResult) -> dict[str, Any]:
    along, at_iterates = path_deviation(sc.arm.fk, res.trace_q, res.trace_r[0],
                                        sc.problem().target, continuous=sc.arm.continuous)
    return {**res.row(), "max_iterate_deviation": at_iterates, "max_path_deviation": along,
            "message": res.message}


def run_comparison(sc: Scenario, cfg: dict[str, Any], names: list[str], progress: Any = None
                   ) -> tuple[pd.DataFrame, dict[tuple[str, str], methods.IKResult]]:
    """One row per (method, system) with counts, accuracy, straightness and wall time;
    ``progress.step()`` after each method (a :class:`study.progress.Progress`, optional)."""
    rows, results = [], {}
    params_of = cfg["comparison"].get("params", {})
    for name in names:
        supported = methods.entry(name).systems
        for kind in cfg["comparison"]["systems"]:
            if kind not in supported:
                continue
            res = sc.solve(name, dict(params_of.get(name, {})), kind)
            results[name, kind] = res
            rows.append(_row(sc, res))
        if progress is not None:
            progress.step()
    cols = ["method", "system", "status", "joint_updates", "jacobian_updates", "observations",
            "secant_updates", "solver_calls", "solver_iterations", "final_error",
            "max_iterate_deviation", "max_path_deviation", "wall_time_s", "message"]
    return pd.DataFrame(rows)[cols], results


def run_pareto(sc: Scenario, cfg: dict[str, Any], names: list[str]) -> pd.DataFrame:
    """Replaced by the Pareto fronts over the scenario suite's evaluation split
    (:mod:`study.suites.report`, ``reports/suite/pareto.png``): a front on the one scenario the
    defaults were tuned on says nothing about fresh scenarios.  Returns an empty table, so the
    one-scenario Pareto figure is no longer written."""
    return pd.DataFrame()


def section(sc: Scenario, cfg: dict[str, Any], names: list[str], out: Path,
            progress: bool = False) -> Section:
    """Every method in ``names`` on the scenario, into ``out``: comparison.csv/md, the orbit
    figure of the known-system runs, and the parameter sweeps behind pareto.png."""
    from study import figures
    from study.progress import Progress
    from study.report import write_table

    t = time.perf_counter()
    paper = cfg_is_paper(cfg)
    bar = Progress("comparison", len(names), "methods", enabled=progress)
    comp, results = run_comparison(sc, cfg, names, bar)
    tables: dict[str, Any] = {"comparison": comp}
    written = write_table(comp, out, "comparison",
                          "Every method on the paper's scenario" if paper
                          else "Every method on the scenario of this run")
    target = sc.problem().target
    known = [r for (n, k), r in results.items() if k == "known"]
    if known:
        written.append(figures.comparison_orbits_figure(sc.arm, known, target,
                                                        out / "comparison_orbits.png"))
    pareto = run_pareto(sc, cfg, names)
    tables["pareto"] = pareto
    if len(pareto):
        written += write_table(pareto, out, "pareto", "Parameter sweeps behind pareto.png")
        written.append(figures.pareto_figure(pareto, out / "pareto.png"))
    bar.close()
    return Section("comparison", tables, written, {"comparison": time.perf_counter() - t})
