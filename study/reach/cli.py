"""``python -m study.reach``: compute the reachability map of one arm and write OUT."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from study.report import remove_previous_outputs, write_manifest

from . import output
from .compute import BatchFK, ReachConfig, build, recall
from .workdir import WORK_FOLDER, ReachError

#: the recall check's stream, apart from the map's own
CHECK_SEED_OFFSET = 1_000_003


def _jobs(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--jobs must be 'auto' or a positive integer, got {text!r}")
    if v < 1:
        raise argparse.ArgumentTypeError(f"--jobs must be 'auto' or a positive integer, got {text!r}")
    return v


DESCRIPTION = ("Reachability map of a catalog arm: per voxel, whether the end frame can be there "
               "(with the best manipulability found) and the fraction of sampled orientations it "
               "can take there.  Resumes from OUT/partial after a kill.")


def parser() -> argparse.ArgumentParser:
    """``python -m study.reach``'s parser (``python -m study reach`` has the same options)."""
    p = argparse.ArgumentParser(prog="python -m study.reach", description=DESCRIPTION)
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``python -m study reach`` / ``python -m study.reach``."""
    d = ReachConfig()
    p.add_argument("--arm", default=d.arm, help="catalog arm (default %(default)s)")
    p.add_argument("--voxel", type=float, default=d.voxel, help="voxel edge [m] (default %(default)s)")
    p.add_argument("--orientations", type=int, default=d.orientations,
                   help="orientations sampled uniformly on SO(3) (default %(default)s)")
    p.add_argument("--samples", type=int, default=d.samples,
                   help="random configurations of the sampling stage (default %(default)s)")
    p.add_argument("--seed", type=int, default=d.seed, help="seed (default %(default)s)")
    p.add_argument("--pos-restarts", type=int, default=d.pos_restarts)
    p.add_argument("--orient-restarts", type=int, default=d.orient_restarts)
    p.add_argument("--waves", type=int, default=d.waves, help="propagation waves at most")
    p.add_argument("--rot-tol", type=float, default=d.rot_tol, help="rotation tolerance [rad]")
    p.add_argument("--chunk", type=int, default=d.chunk, help="voxels per orientation chunk")
    p.add_argument("--check-samples", type=int, default=d.check_samples,
                   help="configurations of the recall check (its own seed; 0: no check)")
    p.add_argument("--jobs", type=_jobs, default="auto",
                   help="engine workers for the orientation stage: 'auto' (in process: "
                        "methods.solve_many on --threads threads) or N (Dask workers, each on one thread)")
    p.add_argument("--threads", type=int, default=None, help="threads of methods.solve_many")
    p.add_argument("--out", default="reports/reach", help="output folder (default %(default)s)")
    p.add_argument("--fresh", action="store_true", help="discard OUT/partial and start over")
    p.add_argument("--keep-work", action="store_true", help="keep OUT/partial after the run")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--no-figures", action="store_true", help="tables only (no PNG figures)")


def main(argv: "list[str] | argparse.Namespace | None" = None) -> int:
    """Build the map; ``argv`` is a command line, or the parsed options of ``python -m study reach``."""
    args = argv if isinstance(argv, argparse.Namespace) else parser().parse_args(argv)
    cfg = ReachConfig(arm=args.arm, voxel=args.voxel, orientations=args.orientations,
                      samples=args.samples, seed=args.seed, pos_restarts=args.pos_restarts,
                      orient_restarts=args.orient_restarts, waves=args.waves, rot_tol=args.rot_tol,
                      chunk=args.chunk, check_samples=args.check_samples)
    out = Path(args.out)
    t0 = time.perf_counter()
    try:
        if args.threads is not None and args.threads < 1:
            raise ReachError(f"--threads must be a positive integer, got {args.threads}")
        m = build(cfg, out, jobs=args.jobs, progress=not args.quiet, fresh=args.fresh,
                  keep=True, threads=args.threads)
    except ReachError as exc:
        print(f"python -m study.reach: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\npython -m study.reach: interrupted; the work saved in {out / WORK_FOLDER} is kept: "
              "run the same command again to resume", file=sys.stderr)
        return 130
    t1, c1 = time.perf_counter(), time.process_time()
    from models import load_arm
    arm = load_arm(cfg.arm)
    check = recall(arm, m.grid, m.reachable, cfg.check_samples, cfg.seed + CHECK_SEED_OFFSET,
                   BatchFK(arm))
    m.timings["recall_check_s"] = time.perf_counter() - t1
    m.cpu["recall_check_s"] = time.process_time() - c1
    remove_previous_outputs(out)
    written = output.write(m, out, check, cfg.check_samples, figures=not args.no_figures)
    write_manifest(out, written)
    if not args.keep_work:
        import shutil
        shutil.rmtree(out / WORK_FOLDER, ignore_errors=True)
    hit, ok = check
    print(f"python -m study.reach: {cfg.arm}, {int(m.reachable.sum())} of {m.grid.size} voxels "
          f"within reach position-reachable, {int(m.orient_ok.sum())} orientation pairs; recall "
          f"{ok}/{hit}; map {m.timings['total_s']:.1f} s, all {time.perf_counter() - t0:.1f} s "
          f"-> {out}", file=sys.stderr)
    return 0
