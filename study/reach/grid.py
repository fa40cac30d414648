"""The voxel grid over an arm's reach.

Voxel centres are c + h (idx - m) for idx in {0 .. 2m}^3, c the arm's ``reach_center`` (its
first joint), h the voxel edge [m] and m = ceil(rho / h) (rho: ``Arm.reach``, a bound on
||g(q) - c||).  A voxel is *within reach* when its cube comes within rho of c: the distance
from c to the cube's nearest point, ||max(|x - c| - h/2, 0)||, is at most rho; the others
cannot hold an end position and are skipped.  Active voxels (within reach) are numbered
0 .. V-1 in the order of their flat index (i, j, k row-major).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

#: the 26 neighbour offsets (face, edge and corner), in a fixed order
NEIGHBOURS = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if d != (0, 0, 0)])
#: the largest grid accepted (voxels per side): 401^3 = 64 million
MAX_SIDE = 401


class GridError(ValueError):
    """A grid that cannot be built (voxel edge not positive, or too many voxels)."""


@dataclass
class Grid:
    center: np.ndarray   # c [m]
    voxel: float         # h [m]
    radius: float        # rho [m]
    m: int = field(init=False)
    side: int = field(init=False)
    slot: np.ndarray = field(init=False, repr=False)    # flat index -> active number (-1)
    flat: np.ndarray = field(init=False, repr=False)    # active number -> flat index

    def __post_init__(self) -> None:
        h = float(self.voxel)
        if not (np.isfinite(h) and h > 0):
            raise GridError(f"voxel edge must be a positive number of metres, got {self.voxel!r}")
        self.center = np.asarray(self.center, float)
        self.m = int(np.ceil(self.radius / h))
        self.side = 2 * self.m + 1
        if self.side > MAX_SIDE:
            raise GridError(f"voxel edge {h:g} m over a reach of {self.radius:.4g} m gives "
                            f"{self.side} voxels a side (more than {MAX_SIDE}): use a larger voxel")
        s = self.side
        idx = np.indices((s, s, s)).reshape(3, -1).T
        off = np.abs((idx - self.m) * h) - h / 2
        near = np.linalg.norm(np.maximum(off, 0.0), axis=1)
        inside = near <= self.radius
        self.flat = np.flatnonzero(inside)
        self.slot = np.full(s ** 3, -1, np.int64)
        self.slot[self.flat] = np.arange(self.flat.size)

    @property
    def size(self) -> int:
        """V, the number of voxels within reach."""
        return int(self.flat.size)

    def ijk(self, active: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) integer indices of the active voxels (or of the given active numbers)."""
        f = self.flat if active is None else self.flat[active]
        s = self.side
        return np.stack([f // (s * s), (f // s) % s, f % s], axis=1)

    def centres(self, active: np.ndarray | None = None) -> np.ndarray:
        """(V, 3) voxel centres [m]."""
        return self.center + self.voxel * (self.ijk(active) - self.m)

    def locate(self, P: np.ndarray) -> np.ndarray:
        """Active number of the voxel holding each point of ``P`` (N, 3); -1 outside."""
        idx = np.floor((np.asarray(P, float) - self.center) / self.voxel + 0.5).astype(np.int64) + self.m
        ok = np.all((idx >= 0) & (idx < self.side), axis=1)
        out = np.full(len(idx), -1, np.int64)
        s = self.side
        f = (idx[ok, 0] * s + idx[ok, 1]) * s + idx[ok, 2]
        out[ok] = self.slot[f]
        return out

    def contains(self, active: np.ndarray, P: np.ndarray, slack: float = 1e-9) -> np.ndarray:
        """Whether each point P[i] lies in the cube of voxel active[i] (with ``slack`` [m])."""
        d = np.abs(np.asarray(P, float) - self.centres(active))
        return np.all(d <= self.voxel / 2 + slack, axis=1)

    def neighbours(self, active: np.ndarray) -> np.ndarray:
        """(len(active), 26) active numbers of the neighbours (-1 beyond reach or the grid)."""
        ijk = self.ijk(active)[:, None, :] + NEIGHBOURS[None, :, :]
        ok = np.all((ijk >= 0) & (ijk < self.side), axis=2)
        s = self.side
        f = (ijk[..., 0] * s + ijk[..., 1]) * s + ijk[..., 2]
        out = np.where(ok, self.slot[np.where(ok, f, 0)], -1)
        return out
