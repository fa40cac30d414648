"""``python -m study run``: the paper reproduction, its calibration and the comparison.

Writes into ``--out`` (default ``reports/``): ``config.toml`` (the resolved config),
table1/table2/table3 (CSV + Markdown), fig4-fig7 (the paper's Figures 4-7), convergence.png,
the calibration tables and map (paper scenario only), comparison.csv/md with its orbit and
Pareto figures, a small random-target sweep per real arm under arms/ARM/, index.md linking
all of it (assembled by :mod:`study.index` from the stages that ran) and MANIFEST.txt.
Progress goes to stderr: every stage counts its work (a line at its start and its end in a
log, a live count with the time so far and an ETA on a terminal).

Two processes (:mod:`study.helper`): a helper takes, in order, the kernel compile (when the
per-arm sweeps name a compiled method, :mod:`study.warmup`), the calibration sweeps and the
robustness section, while this process runs the paper runs, the comparison and the suites;
a task the helper has not started when its result is needed runs here.  The per-arm sweeps,
which time solves, run last with the helper idle.  ``--serial`` runs everything here.
"""

from __future__ import annotations

import argparse
import copy
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import methods
import models

from . import calibration, comparison, figures, robustness, suite_report, warmup
from . import guide  # noqa: F401  (registers index.md's "Which formulation when")
from .config import ConfigError, load_config
from .index import IndexContext, controllable_params, write_index
from .paper import (
    PAPER_TABLE2, PAPER_TABLE3, count_table, figure_table, is_paper_scenario, run_paper,
)
from .helper import Helper, Task
from .progress import Progress
from .provenance import write_config
from .report import remove_previous_outputs, write_manifest, write_table
from .scenario import Scenario
from .sweep import MethodSpec, SweepError

DEFAULT_OUT = Path("reports")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE",
                   help="TOML file whose keys override the embedded default study/default.toml "
                        "(default: none, the embedded default alone)")
    p.add_argument("--methods", metavar="SPECS",
                   help="comma-separated methods for the comparison, each name or "
                        "name:param=value[:param=value...], e.g. lm:w=0.1,newton-const "
                        "(default: the config's comparison.methods, else every registered "
                        "non-peer method)")
    p.add_argument("--out", default=str(DEFAULT_OUT), metavar="DIR",
                   help=f"output folder (default: {DEFAULT_OUT}/)")
    p.add_argument("--no-calibration", action="store_true",
                   help="skip the calibration sweeps; their tables, figure and section are "
                        "not written (default: run them)")
    p.add_argument("--no-arms", action="store_true",
                   help="skip the per-arm random-target sweeps (default: run them)")
    p.add_argument("--quiet", action="store_true",
                   help="no progress lines on stderr (default: progress per stage)")
    p.add_argument("--serial", action="store_true",
                   help="every stage in this process (default: a helper process takes the "
                        "kernel compile, the calibration and the robustness section)")


def apply_method_specs(cfg: dict[str, Any], specs: list[str]) -> dict[str, Any]:
    """``cfg`` with ``comparison.methods`` set to the specs' names and each spec's parameters
    merged into ``comparison.params.NAME`` (so the written config reproduces the run).
    A spec is ``name`` or ``name:param=value:...`` (:meth:`study.sweep.MethodSpec.parse`);
    one name with two different parameter sets is an error."""
    cfg = copy.deepcopy(cfg)
    params = cfg["comparison"].setdefault("params", {})
    names: list[str] = []
    seen: dict[str, tuple] = {}
    for raw in specs:
        spec = MethodSpec.parse(raw)
        methods.get(spec.name, **dict(spec.params))   # unknown name / parameter -> named error
        if spec.name in seen and seen[spec.name] != spec.params:
            raise ConfigError(f"--methods: {spec.name!r} is given twice with different "
                              f"parameters ({seen[spec.name]} and {spec.params}); the comparison "
                              "runs one setting per method")
        seen[spec.name] = spec.params
        if spec.params:
            params[spec.name] = {**params.get(spec.name, {}), **dict(spec.params)}
        if spec.name not in names:
            names.append(spec.name)
    cfg["comparison"]["methods"] = names
    return cfg


def run_arm_sweeps(spec: dict[str, Any], out: Path, progress: Progress | None = None
                   ) -> dict[str, Path]:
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
        if progress:
            progress.step()
    return results


def calibration_task(cfg: dict[str, Any], progress: bool = False, here: bool = True
                     ) -> dict[str, Any]:
    """The five calibration tables (a :mod:`study.helper` task)."""
    sc = Scenario.from_config(cfg)
    bar = Progress("calibration", calibration.solve_count(cfg), "solves", enabled=progress,
                   live=None if here else False)
    tables = {"calibration_stop_rule": calibration.stop_rule_table(sc, cfg, bar),
              "calibration_probe": calibration.probe_table(sc, cfg, bar),
              "calibration_grid": calibration.table2_grid(sc, cfg, bar),
              "calibration_sensitivity": calibration.sensitivity_table(sc, cfg, bar),
              "calibration_readings": calibration.readings_table(sc, cfg, bar)}
    bar.close()
    return tables


def robustness_task(cfg: dict[str, Any], out: str, progress: bool = False, here: bool = True
                    ) -> dict[str, Any]:
    """The robustness section into ``out/robustness`` (a :mod:`study.helper` task)."""
    bar = Progress("robustness", robustness.solve_count(robustness.Spec.from_config(cfg)),
                   "solves", enabled=progress, live=None if here else False)
    res = robustness.run_robustness(cfg, Path(out) / "robustness", progress=bar)
    bar.close()
    return res


def _where(name: str, where: str) -> str:
    return name + (" (helper process, overlapped)" if where == "helper" else "")


def run_study(cfg: dict[str, Any], out: Path, only: list[str] | None = None,
              calibrate: bool = True, arms: bool = True, log=print, progress: bool = False,
              source: str | None = None, helper: bool = False) -> dict[str, Any]:
    """Run everything and write ``out``; returns the tables (pandas) by name.

    ``only``: method specs for the comparison (``name`` or ``name:param=value...``).
    The calibration (fitting the paper's open parameters to its Tables 1-2) runs only on
    the paper's scenario.  ``progress``: one line per stage on stderr.  Files a previous run
    listed in ``out/MANIFEST.txt`` are removed first, and this run's files are listed there
    at the end, beside ``config.toml``, the resolved config.  ``helper``: the compile,
    calibration and robustness in a second process (module docstring); the same numbers.
    """
    with Helper(enabled=helper) as second:
        return _run_study(cfg, out, only, calibrate, arms, log, progress, source, second)


def _run_study(cfg: dict[str, Any], out: Path, only: list[str] | None, calibrate: bool,
               arms: bool, log, progress: bool, source: str | None, second: Helper
               ) -> dict[str, Any]:
    if only:
        cfg = apply_method_specs(cfg, only)
    sc = Scenario.from_config(cfg)
    names = comparison.comparison_methods(cfg)  # fail early on a bad name
    paper = is_paper_scenario(cfg)
    if calibrate and not paper:
        log("  calibration skipped: it fits Tables 1-2 of the paper, and this scenario is not "
            "the paper's")
        calibrate = False
    out.mkdir(parents=True, exist_ok=True)
    remove_previous_outputs(out)
    timings: dict[str, float] = {}
    tables: dict[str, Any] = {}
    written: list[Path] = [write_config(out, cfg)]
    tasks: dict[str, Task] = {}
    if arms and warmup.needed(cfg["arms"]["methods"]):
        tasks["kernel compile"] = second.submit(warmup.compile_task, progress=progress)
    if calibrate:
        tasks["calibration sweeps"] = second.submit(calibration_task, cfg, progress=progress)
    if cfg["robustness"]["enabled"]:
        tasks["robustness"] = second.submit(robustness_task, cfg, str(out), progress=progress)

    def stage(name: str, total: int, unit: str = "solves") -> Progress:
        return Progress(name, total, unit, enabled=progress)

    t = time.perf_counter()
    bar = stage("paper runs", 4, "runs")
    runs = run_paper(sc, cfg)
    bar.step(4)
    target = sc.problem().target
    tables["table1"] = count_table(runs, "constant", paper)
    tables["table2"] = count_table(runs, "controllable", paper)
    tables["table3"] = figure_table(runs, paper)
    what = "Table 1: update counts" if paper else "Update counts"
    written += write_table(tables["table1"], out, "table1", f"{what}, constant h")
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
    timings["paper runs and figures"] = time.perf_counter() - t

    t = time.perf_counter()
    bar = stage("comparison", len(names), "methods")
    comp, results = comparison.run_comparison(sc, cfg, names)
    bar.step(len(names))
    tables["comparison"] = comp
    written += write_table(comp, out, "comparison",
                           "Every method on the paper's scenario" if paper
                           else "Every method on the scenario of this run")
    known = [r for (n, k), r in results.items() if k == "known"]
    if known:
        written.append(figures.comparison_orbits_figure(sc.arm, known, target,
                                                        out / "comparison_orbits.png"))
    pareto = comparison.run_pareto(sc, cfg, names)
    tables["pareto"] = pareto
    if len(pareto):
        written += write_table(pareto, out, "pareto", "Parameter sweeps behind pareto.png")
        written.append(figures.pareto_figure(pareto, out / "pareto.png"))
    bar.close()
    timings["comparison"] = time.perf_counter() - t

    t = time.perf_counter()  # scenario suites: every headline over the evaluation split
    bar = stage("scenario suites", suite_report.run_count(cfg), "runs")
    files, tables["suite_section"], suite_tables = suite_report.write_suite(
        cfg, out / "suite", progress=lambda _i: bar.step())
    bar.close()
    written += files
    tables.update(suite_tables)
    timings["scenario suites"] = time.perf_counter() - t

    # the helper's tasks, last queued first: one it has not started runs here meanwhile
    done = {name: task.result() for name, task in reversed(list(tasks.items()))}
    for name, (_, secs, where) in done.items():
        timings[_where(name, where)] = secs
    if "calibration sweeps" in done:
        t = time.perf_counter()
        tables.update(done["calibration sweeps"][0])
        for key in ("stop_rule", "probe", "grid", "sensitivity", "readings"):
            written += write_table(tables[f"calibration_{key}"], out, f"calibration_{key}")
        p = controllable_params(cfg)
        written.append(figures.calibration_figure(
            tables["calibration_grid"], (p["h_increment"], p["orbit_tol"]),
            PAPER_TABLE2["known"], out / "calibration.png"))
        timings["calibration tables and map"] = time.perf_counter() - t
    if "robustness" in done:
        res = done["robustness"][0]
        res["evidence"] = robustness.load_evidence(cfg, out)
        tables["robustness"] = res
        written += res["written"]

    if arms:
        t = time.perf_counter()
        bar = stage("real-arm sweeps", len(cfg["arms"]["names"]), "arms")
        tables["arms"] = run_arm_sweeps(cfg["arms"], out / "arms", bar)
        written += [f for folder in tables["arms"].values() for f in folder.iterdir()]
        bar.close()
        timings["arm sweeps"] = time.perf_counter() - t

    default_cfg = load_config(None)
    if source is None:
        source = ("the embedded default config (`study/default.toml`)" if cfg == default_cfg
                  else "a config given in Python over the embedded default")
    ctx = IndexContext(out=out, cfg=cfg, default_cfg=default_cfg, source=source, sc=sc,
                       runs=runs, tables=tables, timings=timings, written=written)
    written.append(write_index(ctx))
    write_manifest(out, written)
    for name, secs in timings.items():
        log(f"  {name}: {secs:.1f} s")
    return tables


def main(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.config)
        only = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
        out = Path(args.out)
        print(f"ikreform study -> {out}/")
        source = (f"the config `{Path(args.config).name}` over the embedded default"
                  if args.config else "the embedded default config (`study/default.toml`)")
        if only:
            source += f" with `--methods {args.methods}`"
        tables = run_study(cfg, out, only, calibrate=not args.no_calibration,
                           arms=not args.no_arms, progress=not args.quiet, source=source,
                           helper=not args.serial)
    except (ConfigError, methods.MethodError, models.ModelError, SweepError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for key in ("table1", "table2"):
        t = tables[key]
        print(f"{key}: " + "; ".join(
            f"{r.system} {r.joint_updates}/{r.jacobian_updates}"
            + (f" (paper {r.paper_joint_updates}/{r.paper_jacobian_updates})"
               if "paper_joint_updates" in t.columns else "") for r in t.itertuples()))
    print(f"wrote {out / 'index.md'}")
    return 0
