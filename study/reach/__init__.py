"""Reachability maps of real arms: where the end frame can be, and in how many orientations.

``python -m study.reach --arm panda [--voxel 0.05] [--orientations 50] --out reports/reach``
computes the map (:mod:`.compute`: sampling, position flood, orientation solves, propagation;
resumable) and writes the grid, tables and figures (:mod:`.output`); :func:`render` gives the
section of index.md from those files.  See docs/reach.md.
"""

from __future__ import annotations

from .compute import ReachConfig, ReachMap, build, recall
from .section import render
from .workdir import ReachError

__all__ = ["ReachConfig", "ReachMap", "ReachError", "build", "recall", "render"]
