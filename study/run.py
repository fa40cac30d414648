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
import sys
from pathlib import Path
from typing import Any, Iterable

import methods
import models

from study import arms as arm_sweeps
from study import comparison, robustness, warmup
from study.config import ConfigError, load_config
from study.helper import Helper, Task
from study.index import IndexContext, write_index
from study.paper import calibration, is_paper_scenario, reproduce
from study.provenance import write_config
from study.report import remove_previous_outputs, write_manifest
from study.scenario import Scenario
from study.section import Section
from study.suites import report as suite_report
from study.sweep import MethodSpec, SweepError

DEFAULT_OUT = Path("reports")
#: the sections --only and --skip choose from (the paper runs always run: every section reads them)
STAGES = ("calibration", "comparison", "suites", "robustness", "arms")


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
    p.add_argument("--only", metavar="SECTIONS",
                   help=f"comma-separated sections to run, of {', '.join(STAGES)} (the paper runs "
                        "always run: every section reads them) (default: all)")
    p.add_argument("--skip", metavar="SECTIONS",
                   help="comma-separated sections to leave out, of the same names (default: none)")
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


def _where(name: str, where: str) -> str:
    return name + (" (helper process, overlapped)" if where == "helper" else "")


def check_stages(names: Iterable[str], option: str, empty: bool = False) -> list[str]:
    """``names`` if each is one of :data:`STAGES` (and there is one, unless ``empty``), else a
    :class:`ConfigError` naming ``option``."""
    names = [n.strip() for n in names if n.strip()]
    bad = [n for n in names if n not in STAGES]
    if bad or not (names or empty):
        raise ConfigError(f"{option}: {', '.join(map(repr, bad)) or 'nothing'} given; the "
                          f"sections are {', '.join(STAGES)} (the paper runs always run: every "
                          "section reads them)")
    return names


def chosen_stages(only: str | None, skip: str | None) -> list[str]:
    """The sections ``--only`` and ``--skip`` leave (each validated; both may be given)."""
    stages = check_stages(only.split(","), "--only") if only is not None else list(STAGES)
    left_out = set(check_stages(skip.split(","), "--skip")) if skip is not None else set()
    return [s for s in stages if s not in left_out]


def run_study(cfg: dict[str, Any], out: Path, only: list[str] | None = None,
              calibrate: bool = True, arms: bool = True, log=print, progress: bool = False,
              source: str | None = None, helper: bool = False,
              stages: Iterable[str] | None = None) -> dict[str, Any]:
    """Run the sections and write ``out``; returns the tables (pandas) by name.

    ``only``: method specs for the comparison (``name`` or ``name:param=value...``).
    ``stages``: the sections to run (of :data:`STAGES`, default all; the paper runs always
    run); ``calibrate=False`` and ``arms=False`` leave out those two.
    The calibration (fitting the paper's open parameters to its Tables 1-2) runs only on
    the paper's scenario.  ``progress``: one line per stage on stderr.  Files a previous run
    listed in ``out/MANIFEST.txt`` are removed first, and this run's files are listed there
    at the end, beside ``config.toml``, the resolved config.  ``helper``: the compile,
    calibration and robustness in a second process (module docstring); the same numbers.
    """
    chosen = set(STAGES if stages is None else check_stages(stages, "stages", empty=True))
    if not calibrate:
        chosen.discard("calibration")
    if not arms:
        chosen.discard("arms")
    if not cfg["robustness"]["enabled"]:
        chosen.discard("robustness")
    with Helper(enabled=helper) as second:
        return _run_study(cfg, out, only, chosen, log, progress, source, second)


def _run_study(cfg: dict[str, Any], out: Path, only: list[str] | None, chosen: set[str],
               log, progress: bool, source: str | None, second: Helper) -> dict[str, Any]:
    if only:
        cfg = apply_method_specs(cfg, only)
    sc = Scenario.from_config(cfg)
    names = comparison.comparison_methods(cfg)  # fail early on a bad name
    paper = is_paper_scenario(cfg)
    if "calibration" in chosen and not paper:
        log("  calibration skipped: it fits Tables 1-2 of the paper, and this scenario is not "
            "the paper's")
        chosen.discard("calibration")
    out.mkdir(parents=True, exist_ok=True)
    remove_previous_outputs(out)
    sections: list[Section] = [Section("config", files=[write_config(out, cfg)])]
    tasks: dict[str, Task] = {}
    if "arms" in chosen and warmup.needed(cfg["arms"]["methods"]):
        tasks["kernel compile"] = second.submit(warmup.compile_task, progress=progress)
    if "calibration" in chosen:
        tasks["calibration sweeps"] = second.submit(calibration.task, cfg, progress=progress)
    if "robustness" in chosen:
        tasks["robustness"] = second.submit(robustness.task, cfg, str(out), progress=progress)

    reproduction = reproduce.section(sc, cfg, out, progress)
    sections.append(reproduction)
    if "comparison" in chosen:
        sections.append(comparison.section(sc, cfg, names, out, progress))
    if "suites" in chosen:
        sections.append(suite_report.section(cfg, out / "suite", progress))

    # the helper's tasks, last queued first: one it has not started runs here meanwhile
    done = {name: task.result() for name, task in reversed(list(tasks.items()))}
    helped = Section("helper", timings={_where(name, where): secs
                                        for name, (_, secs, where) in done.items()})
    sections.append(helped)
    if "calibration sweeps" in done:
        sections.append(calibration.section(done["calibration sweeps"][0], cfg, out))
    if "robustness" in done:
        sections.append(robustness.section(done["robustness"][0], cfg, out))
    if "arms" in chosen:
        sections.append(arm_sweeps.section(cfg, out / "arms", progress))

    tables: dict[str, Any] = {}
    timings: dict[str, float] = {}
    written: list[Path] = []
    for s in sections:
        tables.update(s.tables)
        timings.update(s.timings)
        written += s.files
    runs = tables.pop("paper_runs")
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
        stages = chosen_stages(args.only, args.skip)
        print(f"ikreform study -> {out}/")
        source = (f"the config `{Path(args.config).name}` over the embedded default"
                  if args.config else "the embedded default config (`study/default.toml`)")
        if only:
            source += f" with `--methods {args.methods}`"
        tables = run_study(cfg, out, only, calibrate=not args.no_calibration,
                           arms=not args.no_arms, progress=not args.quiet, source=source,
                           helper=not args.serial, stages=stages)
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
