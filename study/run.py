"""``python -m study run``: the paper reproduction, its calibration and the comparison.

Writes into ``--out`` (default ``reports/``): table1/table2/table3 (CSV + Markdown),
fig4-fig7 (the paper's Figures 4-7), convergence.png, the calibration tables and map,
comparison.csv/md with its orbit and Pareto figures, a small random-target sweep per real
arm under arms/ARM/, and index.md linking all of it.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import methods
import models

from . import calibration, comparison, figures
from .config import ConfigError, load_config
from .index import controllable_params, write_index
from .paper import PAPER_TABLE2, PAPER_TABLE3, count_table, figure_table, run_paper
from .report import remove_previous_outputs, write_manifest, write_table
from .scenario import Scenario
from .sweep import SweepError

DEFAULT_OUT = Path("reports")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", help="TOML file overriding the embedded default (study/default.toml)")
    p.add_argument("--methods", help="comma-separated methods for the comparison (default: all)")
    p.add_argument("--out", default=str(DEFAULT_OUT), help="output folder (default: reports/)")
    p.add_argument("--no-calibration", action="store_true",
                   help="skip the calibration sweeps (their tables and figure are not written)")
    p.add_argument("--no-arms", action="store_true",
                   help="skip the per-arm random-target sweeps")


def run_arm_sweeps(spec: dict[str, Any], out: Path) -> dict[str, Path]:
    """A fresh small sweep per real arm (``[arms]`` of the config) into ``out/ARM``."""
    from .sweep import run_sweep

    results = {}
    for arm in spec["names"]:
        folder = out / arm
        if folder.exists():  # a fresh run: never resume from files an older code wrote
            shutil.rmtree(folder)
        run_sweep(arm, "position", spec["targets"], spec["seed"], spec["methods"], folder,
                  restarts=spec["restarts"], max_iter=spec["max_iter"], tol=spec["tol"],
                  jobs=1, keep_store=False)  # one process: undisturbed times per solve
        results[arm] = folder
    return results


def run_study(cfg: dict[str, Any], out: Path, only: list[str] | None = None,
              calibrate: bool = True, arms: bool = True, log=print) -> dict[str, Any]:
    """Run everything and write ``out``; returns the tables (pandas) by name.

    Files a previous run listed in ``out/MANIFEST.txt`` are removed first, and this run's
    files are listed there at the end.
    """
    sc = Scenario.from_config(cfg)
    names = comparison.comparison_methods(cfg, only)  # fail early on a bad name
    out.mkdir(parents=True, exist_ok=True)
    remove_previous_outputs(out)
    timings: dict[str, float] = {}
    tables: dict[str, Any] = {}
    written: list[Path] = []

    t = time.perf_counter()
    runs = run_paper(sc, cfg)
    target = sc.problem().target
    tables["table1"] = count_table(runs, "constant")
    tables["table2"] = count_table(runs, "controllable")
    tables["table3"] = figure_table(runs)
    written += write_table(tables["table1"], out, "table1", "Table 1: update counts, constant h")
    written += write_table(tables["table2"], out, "table2",
                           "Table 2: update counts, controllable h")
    written += write_table(tables["table3"], out, "table3",
                           "Table 3: figures and the runs they show")
    for fig, (system, mode) in PAPER_TABLE3.items():
        run = runs[system, mode]
        written.append(figures.orbit_figure(
            sc.arm, run.result, target, f"Fig. {fig}: {system} system, {mode} h",
            out / f"fig{fig}.png", run.path_deviation))
    written.append(figures.convergence_figure(
        {f"{s}, {m} h": r.result for (s, m), r in runs.items()}, target, sc.tol,
        out / "convergence.png"))
    timings["paper runs and figures"] = time.perf_counter() - t

    if calibrate:
        t = time.perf_counter()
        tables["calibration_stop_rule"] = calibration.stop_rule_table(sc, cfg)
        tables["calibration_probe"] = calibration.probe_table(sc, cfg)
        tables["calibration_grid"] = calibration.table2_grid(sc, cfg)
        tables["calibration_sensitivity"] = calibration.sensitivity_table(sc, cfg)
        tables["calibration_readings"] = calibration.readings_table(sc, cfg)
        for key in ("stop_rule", "probe", "grid", "sensitivity", "readings"):
            written += write_table(tables[f"calibration_{key}"], out, f"calibration_{key}")
        p = controllable_params(cfg)
        written.append(figures.calibration_figure(
            tables["calibration_grid"], (p["h_increment"], p["orbit_tol"]),
            PAPER_TABLE2["known"], out / "calibration.png"))
        timings["calibration sweeps"] = time.perf_counter() - t

    t = time.perf_counter()
    comp, results = comparison.run_comparison(sc, cfg, names)
    tables["comparison"] = comp
    written += write_table(comp, out, "comparison", "Every method on the paper's scenario")
    known = [r for (n, k), r in results.items() if k == "known"]
    written.append(figures.comparison_orbits_figure(sc.arm, known, target,
                                                    out / "comparison_orbits.png"))
    pareto = comparison.run_pareto(sc, cfg, names)
    tables["pareto"] = pareto
    if len(pareto):
        written += write_table(pareto, out, "pareto", "Parameter sweeps behind pareto.png")
        written.append(figures.pareto_figure(pareto, out / "pareto.png"))
    timings["comparison"] = time.perf_counter() - t

    if arms:
        t = time.perf_counter()
        tables["arms"] = run_arm_sweeps(cfg["arms"], out / "arms")
        written += [f for folder in tables["arms"].values() for f in folder.iterdir()]
        timings["arm sweeps"] = time.perf_counter() - t

    written.append(write_index(out, cfg, sc, runs, tables, timings, calibrate, written))
    write_manifest(out, written)
    for stage, secs in timings.items():
        log(f"  {stage}: {secs:.1f} s")
    return tables


def main(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.config)
        only = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
        out = Path(args.out)
        print(f"ikreform study -> {out}/")
        tables = run_study(cfg, out, only, calibrate=not args.no_calibration,
                           arms=not args.no_arms)
    except (ConfigError, methods.MethodError, models.ModelError, SweepError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for key in ("table1", "table2"):
        t = tables[key]
        print(f"{key}: " + "; ".join(
            f"{r.system} {r.joint_updates}/{r.jacobian_updates} "
            f"(paper {r.paper_joint_updates}/{r.paper_jacobian_updates})" for r in t.itertuples()))
    print(f"wrote {out / 'index.md'}")
    return 0
