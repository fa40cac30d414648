"""``python -m study.redundancy [--config FILE] [--scenarios N] [--split evaluation|tuning]
--out reports/redundancy``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from study.report import remove_previous_outputs, write_manifest, write_table

from .run import load, run
from .tables import goal_table, improvement_figure, summary_table


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m study.redundancy", description=__doc__)
    ap.add_argument("--config", default=None, help="TOML (default: study/redundancy/default.toml)")
    ap.add_argument("--scenarios", type=int, default=None, help="scenarios per arm and task")
    ap.add_argument("--split", choices=("evaluation", "tuning"), default="evaluation",
                    help="the suite's split the scenarios come from (the committed section: "
                         "evaluation; tuning: a check of the defaults on scenarios it never uses)")
    ap.add_argument("--out", required=True, type=Path)
    args = ap.parse_args(argv)
    cfg = load(args.config)
    if args.scenarios is not None:
        if args.scenarios < 1:
            ap.error("--scenarios must be >= 1")
        cfg["scenarios"] = args.scenarios
    cfg["split"] = args.split
    t0 = time.perf_counter()
    runs = run(cfg)
    args.out.mkdir(parents=True, exist_ok=True)
    remove_previous_outputs(args.out)
    written = []
    runs_path = args.out / "runs.csv"
    runs.to_csv(runs_path, index=False, float_format="%.10g")
    written.append(runs_path)
    summary = summary_table(runs, cfg["baseline"])
    written += write_table(summary, args.out, "summary", "Redundancy: per arm, task, objective, method",
                           note=f"{cfg['scenarios']} {args.split} scenarios per arm and task; known system.")
    written += write_table(goal_table(summary, cfg), args.out, "goal", "Redundancy: the goal")
    written.append(improvement_figure(summary, args.out / "improvement.png"))
    write_manifest(args.out, written)
    print(f"redundancy: {len(runs)} solves in {time.perf_counter() - t0:.0f} s -> {args.out}",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
