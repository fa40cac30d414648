"""The reachability map, in stages that each resume from their saved result.

Definitions (h the voxel edge, c_v the centre of voxel v, R_1..R_K the sampled orientations):

- voxel v is *position-reachable* when some configuration q within the joint limits puts the
  end frame in v's cube; the evidence is a stored q whose forward kinematics lies in the cube
  (re-checked by Pinocchio at the end, :func:`verify`);
- orientation k is *reachable at v* when some q within the limits puts the end frame within
  h/2 of c_v (the ball inscribed in the cube) with rotation error ||log(R_k R(q)^T)|| <
  ``rot_tol``; the voxel's *orientation fraction* is the share of the K orientations found so;
- the voxel's *manipulability* is the largest Yoshikawa w(q) = sqrt(det(J J^T)) (J the 6 x n
  world-aligned frame Jacobian) over the configurations found in it, the stored q being the
  one that attains it (its w recomputed from Pinocchio's Jacobian).

A solver that fails proves nothing, so every "not found" is a lower bound; the cheap evidence
comes first:

A. *sampling*: ``samples`` configurations drawn uniformly within the limits (seeded), their end
   frames computed at once (:mod:`study.reach.kinematics`); every voxel hit is reachable, with
   the hit of largest w as its q; for each (voxel, orientation) the hit whose rotation is
   nearest R_k among the hits nearest to it is kept as that pair's IK seed;
B. *position flood*: waves over the voxels within reach not yet reachable that touch a
   reachable one (26-neighbourhood; the workspace is connected, so its voxels are too): IK to
   c_v with tol h/2 from the q of the first reachable neighbour (``pos_restarts`` restarts),
   until a wave finds nothing new; each voxel is tried once;
C. *orientations*: for every reachable voxel and orientation, pose IK from the pair's sample
   seed, or the voxel's q where it has none (``orient_restarts`` restarts), in chunks of
   voxels on the engine (:func:`study.engine.run`: in process, or Dask workers);
D. *propagation*: waves over the pairs still not found whose neighbour (same orientation)
   was found in the previous wave, from that neighbour's q, without restarts.

Resuming: each stage's result (each wave, each chunk of C) is saved atomically in
``OUT/partial/`` (:mod:`study.reach.workdir`) and every stage is a deterministic function of
the saved results before it, so a run killed anywhere and run again gives the same map.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Hashable

import numpy as np

import methods
import models
from study import engine
from study.progress import NoProgress, Progress

from . import kinematics
from .grid import Grid, GridError
from .kinematics import BatchFK, manipulability_pinocchio, uniform_rotations
from .workdir import WORK_FOLDER, ReachError, WorkDir

#: configurations per sampling chunk
SAMPLE_CHUNK = 1 << 16
SLACK = 1e-9
#: found (voxel, orientation) pairs re-checked by Pinocchio at the end (a seeded sample)
PAIR_CHECKS = 5000


@dataclass(frozen=True)
class ReachConfig:
    """The settings of one map (every one is part of the map: a resume must use the same)."""

    arm: str = "panda"
    voxel: float = 0.05          # h [m]
    orientations: int = 50       # K
    samples: int = 1_000_000     # stage A
    seed: int = 0
    pos_restarts: int = 5        # stage B
    orient_restarts: int = 0     # stage C (2 finds 0.3 % more pairs at 2.2x its CPU time)
    waves: int = 8               # stage D, at most
    rot_tol: float = 1e-3        # [rad]
    max_iter: int = 30
    chunk: int = 1024            # voxels per chunk of stage C
    check_samples: int = 1_000_000   # the recall check (its own seed)

    def validate(self) -> None:
        """Raise :class:`ReachError` naming the first bad parameter."""
        if not isinstance(self.arm, str) or self.arm not in models.CATALOG:
            raise ReachError(f"arm {self.arm!r} is not a catalog arm; catalog arms are "
                             f"{sorted(models.CATALOG)}")
        if isinstance(self.voxel, bool) or not isinstance(self.voxel, (int, float)) or not (
                math.isfinite(self.voxel) and self.voxel > 0):
            raise ReachError(f"voxel must be a positive number of metres, got {self.voxel!r}")
        ints = {"orientations": 1, "samples": 0, "seed": 0, "pos_restarts": 0, "orient_restarts": 0,
                "waves": 0, "max_iter": 1, "chunk": 1, "check_samples": 0}
        for name, least in ints.items():
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise ReachError(f"{name} must be an integer >= {least}, got {v!r}")
        if self.orientations > 10_000:
            raise ReachError(f"orientations must be at most 10000, got {self.orientations}")
        if isinstance(self.rot_tol, bool) or not isinstance(self.rot_tol, (int, float)) or not (
                1e-12 <= self.rot_tol < math.pi):
            raise ReachError(f"rot_tol must be a number of radians in [1e-12, pi), got {self.rot_tol!r}")

    def settings(self) -> dict[str, Any]:
        """What a resume must share (``chunk`` too: a chunk's restart seeds follow its index)."""
        d = asdict(self)
        d.pop("check_samples")   # the check reads the map, it is not part of it
        return d


def _seed(seed: int, stage: int, k: int) -> int:
    """A solve seed per stage and wave/chunk (non-negative, below 2**62)."""
    return (seed * 1_000_003 + stage * 100_003 + k * 101) % (1 << 62)


@dataclass
class Context:
    """What every stage works on: the arm, its grid, FK, the orientations."""

    cfg: ReachConfig
    arm: models.Arm
    grid: Grid
    fk: BatchFK
    rotations: np.ndarray
    work: WorkDir
    progress: bool = True
    threads: int | None = None


def make_context(cfg: ReachConfig, folder: Path, progress: bool = True,
                 fresh: bool = False) -> Context:
    cfg.validate()
    arm = models.load_arm(cfg.arm)
    try:
        grid = Grid(arm.reach_center, float(cfg.voxel), arm.reach)
    except GridError as exc:
        raise ReachError(str(exc)) from exc
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ReachError(f"output folder {folder} exists and is not a folder")
    if fresh:
        shutil.rmtree(folder / WORK_FOLDER, ignore_errors=True)
    work = WorkDir(folder, cfg.settings())
    return Context(cfg, arm, grid, BatchFK(arm), uniform_rotations(cfg.orientations, cfg.seed),
                   work, progress)


def _prog(ctx: Context, stage: str, total: int, unit: str) -> Progress:
    return Progress(f"reach {stage}", total, unit) if ctx.progress else NoProgress()


def _draw(arm: models.Arm, seed: int, stream: int, chunk: int, count: int) -> np.ndarray:
    """Configurations uniform within the limits: chunk ``chunk`` of stream ``stream``."""
    rng = np.random.default_rng([seed, stream, chunk])
    return arm.lower + (arm.upper - arm.lower) * rng.random((count, arm.dof))


def _first_per_group(groups: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Indices of the largest value per group (ties: the first), sorted by group."""
    order = np.lexsort((-values, groups))
    g = groups[order]
    keep = np.ones(len(g), bool)
    keep[1:] = g[1:] != g[:-1]
    return order[keep]


# ----------------------------------------------------------------------------- stage A
def _reduce_numpy(s: np.ndarray, W: np.ndarray, R: np.ndarray, Rk: np.ndarray, offset: int,
                  best_w: np.ndarray, best_g: np.ndarray, seed_val: np.ndarray,
                  seed_g: np.ndarray) -> None:
    """:func:`study.reach._jit.reduce_hits` in numpy (the same choices, ties to the first)."""
    K = Rk.shape[0]
    ok = np.flatnonzero(s >= 0)
    s, W, R = s[ok], W[ok], R[ok]
    sel = _first_per_group(s, W)
    better = W[sel] > best_w[s[sel]]
    best_w[s[sel[better]]] = W[sel[better]]
    best_g[s[sel[better]]] = offset + ok[sel[better]]
    tr = R.reshape(len(R), 9) @ Rk.reshape(K, 9).T        # trace(R_k^T R) = 1 + 2 cos(angle)
    kstar = np.argmax(tr, axis=1)
    key = s * K + kstar
    val = tr[np.arange(len(tr)), kstar]
    sel = _first_per_group(key, val)
    better = val[sel] > seed_val[key[sel]]
    seed_val[key[sel[better]]] = val[sel[better]]
    seed_g[key[sel[better]]] = offset + ok[sel[better]]


def _regenerate(ctx: Context, g: np.ndarray) -> np.ndarray:
    """The sampled configurations of global numbers ``g`` (drawn again, chunk by chunk)."""
    cfg, arm = ctx.cfg, ctx.arm
    out = np.empty((len(g), arm.dof))
    for c in np.unique(g // SAMPLE_CHUNK):
        cnt = min(SAMPLE_CHUNK, cfg.samples - int(c) * SAMPLE_CHUNK)
        Q = _draw(arm, cfg.seed, 1, int(c), cnt)
        m = g // SAMPLE_CHUNK == c
        out[m] = Q[g[m] % SAMPLE_CHUNK]
    return out


def sample(ctx: Context) -> dict[str, np.ndarray]:
    """Stage A (see the module docstring)."""
    saved = ctx.work.load("sampling")
    if saved is not None:
        return saved
    cfg, arm, grid = ctx.cfg, ctx.arm, ctx.grid
    V, K, n = grid.size, cfg.orientations, arm.dof
    best_w = np.full(V, -np.inf)
    best_g = np.full(V, -1, np.int64)
    seed_val = np.full(V * K, -np.inf)
    seed_g = np.full(V * K, -1, np.int64)
    Rk = np.ascontiguousarray(ctx.rotations)
    jit = kinematics._jit()
    reduce = _reduce_numpy if jit is None else jit.reduce_hits
    chunks = math.ceil(cfg.samples / SAMPLE_CHUNK)
    prog = _prog(ctx, "sampling", cfg.samples, "configurations")
    for c in range(chunks):
        cnt = min(SAMPLE_CHUNK, cfg.samples - c * SAMPLE_CHUNK)
        Q = _draw(arm, cfg.seed, 1, c, cnt)
        P, R, W = ctx.fk.fast(Q)
        reduce(grid.locate(P), W, R, Rk, c * SAMPLE_CHUNK, best_w, best_g, seed_val, seed_g)
        prog.step(cnt)
    prog.close()
    hit = best_g >= 0
    best_q = np.full((V, n), np.nan)
    best_q[hit] = _regenerate(ctx, best_g[hit])
    keys = np.flatnonzero(seed_g >= 0)
    out = {"hit": hit, "q": best_q, "w": np.where(hit, best_w, np.nan), "seed_keys": keys,
           "seed_q": _regenerate(ctx, seed_g[keys])}
    ctx.work.save("sampling", **out)
    return out


# ----------------------------------------------------------------------------- stage B
def _solvable(ctx: Context, active: np.ndarray) -> np.ndarray:
    """Whether a voxel's centre is within reach + h/2 of the arm's base (farther, no q comes
    within h/2 of it: ``methods.solve`` refuses such a target, see ``check_reach``)."""
    d = np.linalg.norm(ctx.grid.centres(active) - ctx.arm.reach_center, axis=1)
    return d <= ctx.arm.reach + ctx.cfg.voxel / 2 * (1 - 1e-9)


def flood(ctx: Context, sampled: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Stage B (see the module docstring): waves until one finds nothing new."""
    cfg, grid = ctx.cfg, ctx.grid
    st = ctx.work.load("position")
    if st is None:
        hit = sampled["hit"]
        st = {"reach": hit.copy(), "q": sampled["q"].copy(), "w": sampled["w"].copy(),
              "tried": np.zeros(grid.size, bool), "evidence": hit.astype(np.int8),
              "wave": np.array(0), "done": np.array(False)}
    if bool(st["done"]):
        return st
    nb = grid.neighbours(np.arange(grid.size))
    centres = grid.centres()
    prog = _prog(ctx, "position", grid.size - int(st["reach"].sum()), "voxels")
    while True:
        reach = st["reach"]
        rn = (nb >= 0) & reach[np.maximum(nb, 0)]
        cand = np.flatnonzero(~reach & ~st["tried"] & rn.any(axis=1))
        if cand.size == 0:
            st["done"] = np.array(True)
            ctx.work.save("position", **st)
            break
        st["tried"][cand] = True
        cand = cand[_solvable(ctx, cand)]
        src = nb[cand, np.argmax(rn[cand], axis=1)]
        q0 = st["q"][src]
        # the centre without restarts, with them, then the cube's point nearest the base
        # (a voxel that the outer boundary of the workspace cuts near a corner)
        for attempt, restarts in enumerate((0, cfg.pos_restarts, cfg.pos_restarts)):
            if cand.size == 0:
                break
            target, tol = centres[cand], cfg.voxel / 2
            if attempt == 2:
                near = np.clip(ctx.arm.reach_center, target - cfg.voxel / 2, target + cfg.voxel / 2)
                target, tol = target + 0.9 * (near - target), cfg.voxel / 20
            res = methods.solve_many(ctx.arm, target, q0=q0, tol=tol,
                                   restarts=restarts, max_iter=cfg.max_iter,
                                   seed=_seed(cfg.seed, 2 + 10 * attempt, int(st["wave"])),
                                   threads=ctx.threads)
            # a failed solve still ends somewhere: in the cube, that q is evidence too
            P, _, W = ctx.fk.fast(res.q)
            inside = ctx.grid.contains(cand, P) & np.all(
                (res.q >= ctx.arm.lower) & (res.q <= ctx.arm.upper), axis=1)
            found = res.converged | inside
            good = cand[found]
            st["reach"][good] = True
            st["q"][good] = res.q[found]
            st["w"][good] = W[found]
            st["evidence"][good] = 2
            cand, q0 = cand[~found], q0[~found]
        st["wave"] = np.array(int(st["wave"]) + 1)
        ctx.work.save("position", **st)
        prog.step(int(cand.size))
    prog.close()
    return st


# ----------------------------------------------------------------------------- stage C
class OrientWorkload:
    """Stage C's chunks as engine jobs ``("orient", chunk)``: each worker reads the saved
    stages A and B from ``OUT/partial`` (a local disk, or one every worker shares) and solves its
    chunk's pairs; the client writes each chunk's file."""

    def __init__(self, folder: str, cfg: ReachConfig, threads: int | None):
        self.folder, self.cfg, self.threads = folder, cfg, threads

    def cache_key(self) -> Hashable:
        return ("reach-orient", self.folder, json.dumps(asdict(self.cfg), sort_keys=True),
                self.threads)

    def setup(self) -> Any:
        ctx = make_context(self.cfg, Path(self.folder), progress=False)
        ctx.threads = self.threads
        sampled = ctx.work.load("sampling")
        pos = ctx.work.load("position")
        if sampled is None or pos is None:
            raise ReachError(f"{ctx.work.path}: stages A and B must be saved before stage C")
        return ctx, sampled, pos, np.flatnonzero(pos["reach"])

    def run(self, context: Any, job: engine.Job) -> dict[str, Any]:
        ctx, sampled, pos, rv = context
        ci = int(job[1])
        return {"chunk": ci, **solve_chunk(ctx, sampled, pos, rv, ci)}


def solve_chunk(ctx: Context, sampled: dict[str, np.ndarray], pos: dict[str, np.ndarray],
                rv: np.ndarray, ci: int) -> dict[str, np.ndarray]:
    """The pose solves of chunk ``ci`` of stage C: ok (v, K) and q (v, K, n)."""
    cfg, arm = ctx.cfg, ctx.arm
    K, n = cfg.orientations, arm.dof
    allv = rv[ci * cfg.chunk:(ci + 1) * cfg.chunk]
    okv = _solvable(ctx, allv)
    vs = allv[okv]
    keys = (vs[:, None] * K + np.arange(K)[None, :]).ravel()
    at = np.searchsorted(sampled["seed_keys"], keys)
    at = np.minimum(at, max(len(sampled["seed_keys"]) - 1, 0))
    has = (sampled["seed_keys"][at] == keys) if len(sampled["seed_keys"]) else np.zeros(len(keys), bool)
    q0 = np.repeat(pos["q"][vs], K, axis=0)
    if has.any():
        q0[has] = sampled["seed_q"][at[has]]
    q0 = np.clip(q0, arm.lower, arm.upper)
    targets = np.repeat(ctx.grid.centres(vs), K, axis=0)
    rots = np.tile(ctx.rotations, (len(vs), 1, 1))
    res = methods.solve_many(arm, targets, rotations=rots, q0=q0, tol=cfg.voxel / 2, rot_tol=cfg.rot_tol,
                           restarts=cfg.orient_restarts, max_iter=cfg.max_iter,
                           seed=_seed(cfg.seed, 3, ci), threads=ctx.threads)
    ok = np.zeros((len(allv), K), bool)
    q = np.full((len(allv), K, n), np.nan)
    ok[okv] = res.converged.reshape(len(vs), K)
    q[okv] = np.where(res.converged[:, None], res.q, np.nan).reshape(len(vs), K, n)
    return {"ok": ok, "q": q}


def orient(ctx: Context, sampled: dict[str, np.ndarray], pos: dict[str, np.ndarray],
           jobs: int | str | None = "auto") -> tuple[np.ndarray, np.ndarray, str]:
    """Stage C: (ok (Vr, K), q (Vr, K, n), the executor used)."""
    cfg = ctx.cfg
    rv = np.flatnonzero(pos["reach"])
    nchunks = math.ceil(len(rv) / cfg.chunk)
    todo = [("orient", ci) for ci in range(nchunks) if not ctx.work.file(f"orient-{ci:05d}").is_file()]
    kind = "resumed"
    if todo:
        if jobs == "auto":
            jobs = 1
        workers = engine.check_jobs(jobs, None)
        threads = 1 if workers > 1 else ctx.threads
        workload = OrientWorkload(str(ctx.work.path.parent), cfg, threads)
        prog = _prog(ctx, "orientations", sum(len(rv[ci * cfg.chunk:(ci + 1) * cfg.chunk])
                                              for _, ci in todo) * cfg.orientations, "pose solves")

        def on_chunk(result: engine.ChunkResult) -> None:
            for row in result.rows:
                ctx.work.save(f"orient-{row['chunk']:05d}", ok=row["ok"], q=row["q"])
                prog.step(int(row["ok"].size))

        with engine.open_executor(jobs=workers, preload=("study.reach.compute",)) as ex:
            kind = f"{ex.kind}, {ex.workers()} worker(s)"
            if workers == 1:   # in process: this context, not a second one
                for job in todo:
                    on_chunk(engine.ChunkResult(0, [{"chunk": job[1], **solve_chunk(
                        ctx, sampled, pos, rv, int(job[1]))}], "in-process", "", 0.0, 0.0))
            else:
                engine.run(workload, todo, ex, on_chunk, size=1)
        prog.close()
    oks, qs = [], []
    for ci in range(nchunks):
        z = ctx.work.load(f"orient-{ci:05d}")
        assert z is not None
        oks.append(z["ok"])
        qs.append(z["q"])
    K, n = cfg.orientations, ctx.arm.dof
    if not oks:
        return np.zeros((0, K), bool), np.zeros((0, K, n)), kind
    return np.concatenate(oks), np.concatenate(qs), kind


# ----------------------------------------------------------------------------- stage D
def propagate(ctx: Context, pos: dict[str, np.ndarray], ok: np.ndarray,
              q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage D: (ok, q, found-in-stage-D mask) after at most ``waves`` waves."""
    cfg, grid, arm = ctx.cfg, ctx.grid, ctx.arm
    st = ctx.work.load("propagate")
    if st is None:
        st = {"ok": ok.copy(), "q": q.copy(), "new": ok.copy(), "wave": np.array(0),
              "found": np.zeros_like(ok)}
    rv = np.flatnonzero(pos["reach"])
    where = np.full(grid.size, -1, np.int64)
    where[rv] = np.arange(len(rv))
    nb = grid.neighbours(rv)
    NB = np.where(nb >= 0, where[np.maximum(nb, 0)], -1)        # (Vr, 26), -1: not reachable
    centres = grid.centres(rv)
    solvable = _solvable(ctx, rv)
    prog = _prog(ctx, "propagation", max(cfg.waves - int(st["wave"]), 0), "waves")
    while int(st["wave"]) < cfg.waves:
        src_new = (NB[:, :, None] >= 0) & st["new"][np.maximum(NB, 0)]   # (Vr, 26, K)
        anyn = src_new.any(axis=1) & ~st["ok"] & solvable[:, None]
        r, k = np.nonzero(anyn)
        if r.size == 0:
            break
        j = np.argmax(src_new[r, :, k], axis=1)
        src = NB[r, j]
        res = methods.solve_many(arm, centres[r], rotations=ctx.rotations[k], q0=st["q"][src, k],
                               tol=cfg.voxel / 2, rot_tol=cfg.rot_tol, restarts=0,
                               max_iter=cfg.max_iter, seed=_seed(cfg.seed, 4, int(st["wave"])),
                               threads=ctx.threads)
        new = np.zeros_like(st["ok"])
        g = res.converged
        new[r[g], k[g]] = True
        st["ok"][r[g], k[g]] = True
        st["found"][r[g], k[g]] = True
        st["q"][r[g], k[g]] = res.q[g]
        st["new"] = new
        st["wave"] = np.array(int(st["wave"]) + 1)
        ctx.work.save("propagate", **st)
        prog.step()
    prog.close()
    return st["ok"], st["q"], st["found"]


# ----------------------------------------------------------------------------- the map
@dataclass
class ReachMap:
    """The finished map over the V voxels within reach (see the module docstring)."""

    cfg: ReachConfig
    grid: Grid
    reachable: np.ndarray        # (V,) bool
    evidence: np.ndarray         # (V,) 0 none, 1 sampling, 2 IK (stage B)
    tried: np.ndarray            # (V,) bool: IK tried in stage B
    q: np.ndarray                # (V, n), NaN where not reachable
    manipulability: np.ndarray   # (V,), NaN where not reachable
    orient_ok: np.ndarray        # (V, K) bool
    orient_stage: np.ndarray     # (V, K) 0 not found, 3 stage C, 4 stage D
    orient_q: np.ndarray | None = None   # (V, K, n): the q found per pair (NaN: none)
    pairs_checked: int = 0       # found pairs re-checked by Pinocchio (a seeded sample)
    pairs_refuted: int = 0       # of them, refuted (removed from the map)
    verified: int = 0            # reachable voxels whose stored q FK re-checked
    dropped: int = 0             # reachable voxels whose stored q did not (removed)
    executor: str = ""
    timings: dict[str, float] = field(default_factory=dict)   # wall [s] per stage
    cpu: dict[str, float] = field(default_factory=dict)       # this process's CPU [s] per stage

    @property
    def fraction(self) -> np.ndarray:
        return self.orient_ok.sum(axis=1) / self.cfg.orientations


def verify(arm: models.Arm, grid: Grid, active: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Whether Pinocchio's forward kinematics (``Arm.fk``) at each stored q lies in its voxel's
    cube (1e-9 m slack) and q within the joint limits (1e-9 slack)."""
    if len(active) == 0:
        return np.zeros(0, bool)
    P = np.array([arm.fk(q) for q in Q])
    inside = grid.contains(active, P, SLACK)
    lim = np.all((Q >= arm.lower - SLACK) & (Q <= arm.upper + SLACK), axis=1)
    return inside & lim


def verify_pairs(arm: models.Arm, grid: Grid, rotations: np.ndarray, v: np.ndarray, k: np.ndarray,
                 Q: np.ndarray, tol: float, rot_tol: float) -> np.ndarray:
    """Whether Pinocchio puts the end frame at each Q[i] within ``tol`` of voxel v[i]'s centre
    with rotation error ||log(R_k R(q)^T)|| < ``rot_tol``, q within the limits."""
    import pinocchio as pin
    c = grid.centres(v) if len(v) else np.zeros((0, 3))
    out = np.zeros(len(v), bool)
    for i in range(len(v)):
        q = Q[i]
        if not np.all((q >= arm.lower - SLACK) & (q <= arm.upper + SLACK)):
            continue
        T = arm.placement(q)
        rot = float(np.linalg.norm(pin.log3(rotations[k[i]] @ T.rotation.T)))
        out[i] = np.linalg.norm(T.translation - c[i]) < tol and rot < rot_tol
    return out


def build(cfg: ReachConfig, folder: Path, *, jobs: int | str | None = "auto", progress: bool = True,
          fresh: bool = False, keep: bool = False, threads: int | None = None) -> ReachMap:
    """Compute (or resume) the map of ``cfg`` with its work files in ``folder/partial``."""
    t: dict[str, float] = {}
    cpu: dict[str, float] = {}
    t0, c0 = time.perf_counter(), time.process_time()
    last = [t0, c0]

    def lap(name: str) -> None:
        now, cnow = time.perf_counter(), time.process_time()
        t[name], cpu[name] = now - last[0], cnow - last[1]
        last[:] = [now, cnow]

    ctx = make_context(cfg, folder, progress, fresh)
    ctx.threads = threads
    lap("setup_s")
    sampled = sample(ctx)
    lap("sampling_s")
    pos = flood(ctx, sampled)
    lap("position_s")
    ok, qk, kind = orient(ctx, sampled, pos, jobs)
    lap("orientations_s")
    ok2, qk2, found = propagate(ctx, pos, ok, qk)
    lap("propagation_s")
    V, K, n = ctx.grid.size, cfg.orientations, ctx.arm.dof
    rv = np.flatnonzero(pos["reach"])
    q, w = pos["q"].copy(), pos["w"].copy()
    # the best manipulability over every configuration found in the voxel
    flat_ok = ok2.reshape(-1)
    if flat_ok.any():
        Qs = qk2.reshape(-1, n)[flat_ok]
        owner = np.repeat(rv, K)[flat_ok]
        _, _, W = ctx.fk.fast(Qs)
        sel = _first_per_group(owner, W)
        better = W[sel] > w[owner[sel]]
        w[owner[sel[better]]] = W[sel[better]]
        q[owner[sel[better]]] = Qs[sel[better]]
    good = verify(ctx.arm, ctx.grid, rv, q[rv])
    reachable = pos["reach"].copy()
    reachable[rv[~good]] = False
    wp = np.full(V, np.nan)
    wp[rv[good]] = manipulability_pinocchio(ctx.arm, q[rv[good]])
    q[~reachable] = np.nan
    orient_ok = np.zeros((V, K), bool)
    stage = np.zeros((V, K), np.int8)
    orient_ok[rv] = ok2
    stage[rv] = np.where(ok, 3, np.where(found, 4, 0))
    orient_ok[~reachable] = False
    stage[~reachable] = 0
    orient_q = np.full((V, K, n), np.nan)
    orient_q[rv] = qk2
    orient_q[~orient_ok] = np.nan
    v, k = np.nonzero(orient_ok)
    pick = np.sort(np.random.default_rng([cfg.seed, 11]).permutation(len(v))[:PAIR_CHECKS])
    bad = ~verify_pairs(ctx.arm, ctx.grid, ctx.rotations, v[pick], k[pick], orient_q[v[pick], k[pick]],
                        cfg.voxel / 2, cfg.rot_tol)
    orient_ok[v[pick[bad]], k[pick[bad]]] = False
    stage[v[pick[bad]], k[pick[bad]]] = 0
    lap("finish_s")
    t["total_s"], cpu["total_s"] = time.perf_counter() - t0, time.process_time() - c0
    m = ReachMap(cfg, ctx.grid, reachable, np.where(reachable, pos["evidence"], 0), pos["tried"], q,
                 wp, orient_ok, stage, orient_q, len(pick), int(bad.sum()), int(good.sum()),
                 int((~good).sum()), kind, t, cpu)
    if not keep:
        ctx.work.remove()
    return m


def recall(arm: models.Arm, grid: Grid, reachable: np.ndarray, samples: int, seed: int,
           fk: BatchFK | None = None) -> tuple[int, int]:
    """(voxels hit by the end frames of ``samples`` configurations uniform within the limits,
    drawn on a stream of their own; how many of them the map marks reachable)."""
    fk = fk or BatchFK(arm)
    hit = np.zeros(grid.size, bool)
    for c in range(math.ceil(samples / SAMPLE_CHUNK)):
        cnt = min(SAMPLE_CHUNK, samples - c * SAMPLE_CHUNK)
        P, _, _ = fk.fast(_draw(arm, seed, 7, c, cnt), manip=False)
        s = grid.locate(P)
        hit[s[s >= 0]] = True
    return int(hit.sum()), int((hit & reachable).sum())
