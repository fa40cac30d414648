"""The study's command line: python -m study run | sweep | bench | scaling | reach (see --help)."""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> (module that defines add_arguments(parser) and main(args) -> int, help)
SUBCOMMANDS = {
    "run": ("study.run", "run the default study into reports/: the paper's Tables 1-3 and "
                         "Figures 4-7, the calibration, every method compared, real-arm sweeps"),
    "sweep": ("study.sweep", "random-target sweep of methods on one arm"),
    "bench": ("study.bench", "median time per solve against the Robotics Toolbox ik_LM"),
    "scaling": ("study.scaling", "how sweeps scale on the execution engine (prints figures)"),
    "reach": ("study.reach.cli", "reachability map of a catalog arm: positions, orientations, "
                                 "manipulability per voxel (writes reports/reach/)"),
}

DESCRIPTION = ("ikreform's study: inverse-kinematics formulations for redundant arms, measured "
               "side by side.  Each command has its own options: python -m study COMMAND --help.")
EPILOG = """examples:
  python -m study run
  python -m study run --methods lm:w=0.1,newton-const --no-arms --out my-reports
  python -m study sweep --arm panda --targets 50
  python -m study bench --arms panda,ur5
  python -m study reach --arm panda --voxel 0.05 --orientations 50"""


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    parser = argparse.ArgumentParser(prog="python -m study", description=DESCRIPTION,
                                     epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                title="commands")
    modules = {}
    for name, (modname, help_text) in SUBCOMMANDS.items():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        modules[name] = mod
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    return int(modules[args.command].main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
