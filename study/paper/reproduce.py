"""The paper reproduced: its four runs, Tables 1-3 and Figures 4-7 with the convergence plot
(``python -m study run``'s first section; :mod:`study.paper.page` renders it)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from study import figures
from study.progress import Progress
from study.report import write_table
from study.scenario import Scenario
from study.section import Section

from . import PAPER_TABLE3, controllable_params, count_table, figure_table, is_paper_scenario, run_paper


def section(sc: Scenario, cfg: dict[str, Any], out: Path, progress: bool = False) -> Section:
    """The paper's runs on ``sc`` into ``out``: table1-3 (CSV + Markdown), fig4-7.png and
    convergence.png; the runs themselves are the table ``paper_runs``."""
    t = time.perf_counter()
    paper = is_paper_scenario(cfg)
    bar = Progress("paper runs", 4, "runs", enabled=progress)
    runs = run_paper(sc, cfg)
    bar.step(4)
    target = sc.problem().target
    tables: dict[str, Any] = {"paper_runs": runs,
                              "table1": count_table(runs, "constant", paper),
                              "table2": count_table(runs, "controllable", paper),
                              "table3": figure_table(runs, paper)}
    what = "Table 1: update counts" if paper else "Update counts"
    written = write_table(tables["table1"], out, "table1", f"{what}, constant h")
    written += write_table(tables["table2"], out, "table2",
                           f"{'Table 2: update counts' if paper else 'Update counts'}, "
                           "controllable h")
    written += write_table(tables["table3"], out, "table3",
                           "Table 3: figures and the runs they show" if paper
                           else "The figures and the runs they show")
    cp = controllable_params(cfg)
    # the band is the distance from the start-target line only in the "line" reading
    orbit_tol = cp["orbit_tol"] if cp["orbit_test"] == "line" else None
    for fig, (system, mode) in PAPER_TABLE3.items():
        run = runs[system, mode]
        written.append(figures.orbit_figure(
            sc.arm, run.result, target, f"Fig. {fig}: {system} system, {mode} h",
            out / f"fig{fig}.png", run.path_deviation,
            orbit_tol if mode == "controllable" else None))
    written.append(figures.convergence_figure(
        {f"{s}, {m} h": r.result for (s, m), r in runs.items()}, target, sc.tol,
        out / "convergence.png"))
    bar.close()
    return Section("paper", tables, written,
                   {"paper runs and figures": time.perf_counter() - t})
