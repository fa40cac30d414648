"""python -m study.tracking [--config FILE] --out reports/tracking"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .run import Config, compute


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m study.tracking",
                                description="following paths at 1 kHz: tracking error, limits, "
                                            "time per tick, closed loops; pink beside")
    p.add_argument("--config", type=Path, default=None, help="TOML overriding study.tracking.run.Config")
    p.add_argument("--out", type=Path, default=Path("reports/tracking"))
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    files = compute(Config.load(args.config), args.out)
    print(f"wrote {len(files)} files to {args.out} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
