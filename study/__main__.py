"""``python -m study {run,sweep,bench}``; see ``python -m study --help``."""

from __future__ import annotations

import argparse
import importlib
import sys

#: subcommand -> module that defines ``add_arguments(parser)`` and ``main(args) -> int``
SUBCOMMANDS = {
    "run": ("study.run", "run the default study (the paper reproduction and comparison) into reports/"),
    "sweep": ("study.sweep", "random-target sweep of methods on one arm"),
    "bench": ("study.bench", "median time per solve against the Robotics Toolbox ik_LM"),
    "scaling": ("study.scaling", "how sweeps scale on the execution engine (prints figures)"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m study", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    modules = {}
    for name, (modname, help_text) in SUBCOMMANDS.items():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=help_text, description=help_text)
        mod.add_arguments(p)
        modules[name] = mod
    args = parser.parse_args(argv)
    return int(modules[args.command].main(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
