"""Scenario suites: seeded (start, target) scenarios per arm, a tuning and an evaluation split.

A scenario of arm A, split S, number i is drawn by its own generator
``numpy.random.default_rng([crc32(A), seed])`` with ``seed = split_seed(S) + i``: the start
q0 and a second configuration q1 uniform within the arm's joint limits (the paper arm's are
+-pi), target r_d = g(q1).  The pair is kept when the straight-line length ||r_d - g(q0)||
lies in the arm's band; otherwise the same generator draws again, at most ``max_draws``
times (a band that admits no pair is an error naming the arm and the band).  So a scenario
depends only on (arm, seed): reproducible, and independent of the counts and of the order.

The two splits use disjoint seed ranges ``[tuning_seed, tuning_seed + tuning)`` and
``[evaluation_seed, evaluation_seed + evaluation)`` (overlap is a config error).  Defaults may
be picked on the tuning split only; every headline, comparison and Pareto front is computed
on the evaluation split.  The paper's own scenario (its Section 4) is one more member of the
paper arm, split ``"paper"``, reported on its own.

Arms (``[suite.ARM]``): the band is ``band_m`` [m] or ``band_reach`` (fractions of the arm's
reach, the largest distance of the end point from the first joint's axis origin over 2000
seeded configurations); ``tol`` [m], ``enforce_limits``, ``stop_test`` (empty: the default
config's, which the paper arm uses; the real arms test before the step, so the final q is the
one that met the tolerance).  The norm and the iteration cap are the default config's
``[scenario]`` ones.

Every run is one row (:data:`RUN_COLUMNS`: arm, split, scenario, system, method label, status,
counts, path measures, final error, wall time); summaries are computed from the rows
(:mod:`study.suites.report`).  The path measures are :func:`methods.path.path_metrics` with a
fixed ``deviation_samples`` points per joint-space segment (end points included), so a suite of
long traces stays affordable: ``deviation_m`` the largest distance from the closed start-target
segment (the headline measure), ``line_deviation_m`` from the infinite line, ``overshoot_m``
the largest progress beyond the target along the line, ``length_ratio`` path length / line
length.  Success = status ``converged`` and, with limits enforced, the final q
within the limits (1e-9 slack), judged here on the arm, not by the method.
"""

from __future__ import annotations

import math
import time
import zlib
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Callable, Iterable

import numpy as np
import pandas as pd

import methods
import methods.problem
import models
from methods import linalg
from methods.base import wrap_angles
from methods.path import arm_batch_fk, path_metrics

from study.config import ConfigError
from study.scenario import Scenario, arm_named

SPLITS = ("tuning", "evaluation")
SYSTEMS = ("known", "unknown", "broyden")
COUNT_FIELDS = ("joint_updates", "jacobian_updates", "secant_updates", "observations",
                "solver_calls", "solver_iterations")
RUN_COLUMNS = (["arm", "split", "scenario", "seed", "line_length_m", "tol_m", "system", "method",
                "label", "parameter", "value", "status", "success"] + list(COUNT_FIELDS)
               + ["deviation_m", "line_deviation_m", "overshoot_m", "length_ratio",
                  "final_error_m", "wall_time_s", "message"])
LIMIT_SLACK = 1e-9


class SuiteError(ConfigError):
    """A suite that cannot be built (a band admitting no pair, overlapping seeds, ...)."""


@dataclass(frozen=True)
class SuiteScenario:
    """One scenario: arm, split, number, seed, start [rad], target [m] and stop rule."""

    arm: str
    split: str
    index: int
    seed: int
    q0: tuple[float, ...]
    target: tuple[float, ...]
    tol: float
    norm: str
    stop_test: str
    max_iter: int
    enforce_limits: bool

    @property
    def name(self) -> str:
        return f"{self.arm}/{self.split}/{self.index}"

    def problem(self) -> methods.Problem:
        return methods.Problem(q0=np.array(self.q0), target=np.array(self.target), tol=self.tol,
                               norm=self.norm, stop_test=self.stop_test, max_iter=self.max_iter,
                               enforce_limits=self.enforce_limits)

    def line_length(self) -> float:
        arm = arm_named(self.arm)
        return linalg.norm(np.array(self.target) - arm.fk(np.array(self.q0)))


@lru_cache(maxsize=None)
def arm_reach(name: str, samples: int = 2000) -> float:
    """Reach [m]: the largest distance of the end point from the origin of the first joint
    over ``samples`` configurations drawn uniformly within the limits (seed 0)."""
    arm = arm_named(name)
    rng = np.random.default_rng(0)
    arm.fk(arm.random_configuration(rng))
    base = np.array(arm.data.oMi[1].translation)   # the first joint's frame does not move
    pts = np.array([arm.fk(arm.random_configuration(rng)) for _ in range(samples)])
    return float(np.linalg.norm(pts - base, axis=1).max())


def arm_band(spec: dict[str, Any], arm: str) -> tuple[float, float]:
    """(shortest, longest) straight-line length [m] of arm ``arm``'s band."""
    if spec.get("band_m"):
        lo, hi = map(float, spec["band_m"])
    elif spec.get("band_reach"):
        R = arm_reach(arm)
        lo, hi = (float(v) * R for v in spec["band_reach"])
    else:
        raise SuiteError(f"suite.{arm}: give band_m [m] or band_reach (fractions of the reach)")
    if not (0 <= lo < hi):
        raise SuiteError(f"suite.{arm}: band [{lo:g}, {hi:g}] m must satisfy 0 <= low < high")
    return lo, hi


def split_seeds(suite: dict[str, Any], split: str) -> range:
    """The seeds of ``split`` ("tuning" or "evaluation")."""
    if split not in SPLITS:
        raise SuiteError(f"split {split!r} is not one of {list(SPLITS)}")
    start, count = int(suite[f"{split}_seed"]), int(suite[split])
    return range(start, start + count)


def check_splits(suite: dict[str, Any]) -> None:
    a, b = (set(split_seeds(suite, s)) for s in SPLITS)
    if a & b:
        raise SuiteError(f"suite: tuning seeds {min(a)}..{max(a)} and evaluation seeds "
                         f"{min(b)}..{max(b)} overlap; the splits must be disjoint")


def check_config(cfg: dict[str, Any], source: str = "config") -> None:
    """``[suite]`` checked before anything runs: sizes, seeds, arm tables and their bands,
    systems and method names, each a :class:`SuiteError` naming the key."""
    s = cfg["suite"]

    def fail(key: str, what: str, value: Any) -> SuiteError:
        return SuiteError(f"{source}: suite.{key} must be {what}, got {value!r}")

    def whole(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    for key in ("tuning", "evaluation", "max_draws", "deviation_samples", "bootstrap"):
        if not whole(s[key]) or not 1 <= s[key] <= 10_000_000:
            raise fail(key, "an integer >= 1", s[key])
    for key in ("tuning_seed", "evaluation_seed", "bootstrap_seed"):
        if not whole(s[key]) or s[key] < 0:
            raise fail(key, "an integer >= 0", s[key])
    try:
        check_splits(s)
    except SuiteError as exc:
        raise SuiteError(f"{source}: {exc}") from exc
    tables = s.get("arm", {})
    if not s["arms"]:
        raise fail("arms", "a non-empty list of arms with a [suite.arm.NAME] table", s["arms"])
    for arm in s["arms"]:
        if arm not in tables:
            raise SuiteError(f"{source}: suite.arms has {arm!r}, which has no [suite.arm.{arm}] "
                             f"table; tables: {', '.join(sorted(tables))}")
    if s.get("pareto", True) and s["pareto_arm"] not in tables:
        raise SuiteError(f"{source}: suite.pareto_arm {s['pareto_arm']!r} has no "
                         f"[suite.arm.{s['pareto_arm']}] table; tables: {', '.join(sorted(tables))}")
    for bad in [k for k in s["systems"] if k not in SYSTEMS]:
        raise SuiteError(f"{source}: suite.systems has {bad!r}; valid: {', '.join(SYSTEMS)}")
    for name, spec in tables.items():
        where = f"arm.{name}"
        if name not in models.CATALOG:
            raise SuiteError(f"{source}: suite.{where}: {name!r} is not a catalog arm "
                             f"({', '.join(sorted(models.CATALOG))})")
        for bad in [k for k in spec.get("systems", []) if k not in SYSTEMS]:
            raise SuiteError(f"{source}: suite.{where}.systems has {bad!r}; valid: "
                             f"{', '.join(SYSTEMS)}")
        for key in ("band_m", "band_reach"):
            band = spec.get(key, [])
            if band and not (len(band) == 2 and all(isinstance(v, (int, float))
                                                    and math.isfinite(v) for v in band)
                             and 0 <= band[0] < band[1]):
                raise fail(f"{where}.{key}", "[low, high] with 0 <= low < high (or [] for none)",
                           band)
        if not spec.get("band_m") and not spec.get("band_reach"):
            raise SuiteError(f"{source}: suite.{where}: give band_m [m] or band_reach "
                             "(fractions of the reach)")
        tol = spec.get("tol", 1.0)
        if not (isinstance(tol, (int, float)) and math.isfinite(tol) and tol > 0):
            raise fail(f"{where}.tol", "a positive number [m]", tol)
        stop = spec.get("stop_test", "")
        if stop and stop not in methods.problem.STOP_TESTS:
            raise fail(f"{where}.stop_test", f"empty or one of {list(methods.problem.STOP_TESTS)}",
                       stop)
    for key in ("methods", "pareto_methods"):
        for name in s.get(key, []):
            try:
                methods.entry(name)
            except methods.MethodError as exc:
                raise SuiteError(f"{source}: suite.{key} has {name!r}: {exc}") from exc
    if s["goal_method"] not in s["methods"]:
        raise SuiteError(f"{source}: suite.goal_method {s['goal_method']!r} is not one of "
                         f"suite.methods {s['methods']}")


def draw_scenario(arm: str, seed: int, band: tuple[float, float], max_draws: int,
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(q0, target) for ``seed`` with the line length in ``band`` (see module docstring)."""
    a = arm_named(arm)
    rng = np.random.default_rng([zlib.crc32(arm.encode()), int(seed)])
    for _ in range(int(max_draws)):
        q0, q1 = a.random_configuration(rng), a.random_configuration(rng)
        target = a.fk(q1)
        L = linalg.norm(target - a.fk(q0))
        if band[0] <= L <= band[1]:
            return q0, target
    raise SuiteError(f"suite.{arm}: the band [{band[0]:g}, {band[1]:g}] m of line lengths "
                     f"admitted no (start, target) pair in {max_draws} draws (seed {seed})")


def scenarios(cfg: dict[str, Any], arm: str, split: str) -> list[SuiteScenario]:
    """The scenarios of ``arm`` in ``split`` ("tuning", "evaluation" or "paper")."""
    suite, base = cfg["suite"], cfg["scenario"]
    if arm not in suite.get("arm", {}):
        raise SuiteError(f"suite: no [suite.arm.{arm}] table; arms configured: "
                         f"{sorted(suite.get('arm', {}))}")
    spec = suite["arm"][arm]
    common = dict(tol=float(spec["tol"]), norm=base["norm"],
                  stop_test=spec.get("stop_test") or base["stop_test"],
                  max_iter=int(base["max_iter"]), enforce_limits=bool(spec["enforce_limits"]))
    if split == "paper":
        sc = Scenario.from_config(cfg)
        if sc.arm_name != arm:
            return []
        return [SuiteScenario(arm, "paper", 0, -1, sc.q0, sc.target, **{**common, "tol": sc.tol})]
    check_splits(suite)
    band = arm_band(spec, arm)
    out = []
    for i, seed in enumerate(split_seeds(suite, split)):
        q0, target = draw_scenario(arm, seed, band, suite["max_draws"])
        out.append(SuiteScenario(arm, split, i, seed, tuple(map(float, q0)),
                                 tuple(map(float, target)), **common))
    return out


# ---------------------------------------------------------------------------- running
def label_of(name: str, params: dict[str, Any]) -> str:
    """``name`` or ``name:key=value:...`` (the sweep's and the CLI's label)."""
    return ":".join([name] + [f"{k}={v}" for k, v in sorted(params.items())])


def limits_met(arm: Any, q: np.ndarray) -> bool:
    """lower - LIMIT_SLACK <= q <= upper + LIMIT_SLACK, a continuous joint's angle (see
    :attr:`models.Arm.continuous`) judged as its representative in [-pi, pi) (any angle is
    a configuration of it: a method or peer may return pi + e for -pi + e)."""
    q = wrap_angles(q, arm.continuous)
    return bool(np.all(q >= arm.lower - LIMIT_SLACK) and np.all(q <= arm.upper + LIMIT_SLACK))


def run_one(sc: SuiteScenario, name: str, params: dict[str, Any], system: str,
            unknown: dict[str, Any], samples: int) -> dict[str, Any]:
    """One run as a row of :data:`RUN_COLUMNS` (without parameter / value)."""
    arm = arm_named(sc.arm)
    problem = sc.problem()
    sys_params = dict(unknown) if system in ("unknown", "broyden") else {}
    t0 = time.perf_counter()
    res = methods.get(name, **params).solve(problem, methods.make_system(arm, system, **sys_params))
    wall = time.perf_counter() - t0
    r_start = res.trace_r[0]
    pm = path_metrics(arm_batch_fk(arm), res.trace_q, r_start, problem.target, samples=samples,
                      continuous=arm.continuous)
    err = linalg.norm(problem.target - arm.fk(res.q, check=False))
    ok = res.converged and (sc.norm != "2" or err < sc.tol * (1 + 1e-9))
    if sc.enforce_limits:
        ok = ok and limits_met(arm, res.q)
    c = res.counts
    return {"arm": sc.arm, "split": sc.split, "scenario": sc.index, "seed": sc.seed,
            "line_length_m": linalg.norm(problem.target - r_start), "tol_m": sc.tol,
            "system": system, "method": name, "label": label_of(name, params),
            "status": str(res.status), "success": bool(ok),
            **{k: int(getattr(c, k)) for k in COUNT_FIELDS},
            "deviation_m": pm.segment_deviation, "line_deviation_m": pm.line_deviation,
            "overshoot_m": pm.overshoot, "length_ratio": pm.length_ratio, "final_error_m": err,
            "wall_time_s": wall, "message": res.message}


def method_specs(suite: dict[str, Any], params_of: dict[str, dict[str, Any]]
                 ) -> list[tuple[str, dict[str, Any]]]:
    return [(n, dict(params_of.get(n, {}))) for n in suite["methods"]]


def run_runs(jobs: Iterable[tuple[SuiteScenario, str, dict[str, Any], str, str | None, Any]],
             unknown: dict[str, Any], samples: int,
             progress: Callable[[int], None] | None = None) -> pd.DataFrame:
    """Rows of :data:`RUN_COLUMNS` for (scenario, method, params, system, parameter, value)."""
    rows = []
    for i, (sc, name, params, system, key, value) in enumerate(jobs):
        row = run_one(sc, name, params, system, unknown, samples)
        row["parameter"], row["value"] = key or "", "" if value is None else value
        rows.append(row)
        if progress:
            progress(i)
    return pd.DataFrame(rows, columns=RUN_COLUMNS)


def suite_jobs(cfg: dict[str, Any], splits: Iterable[str] = ("evaluation", "paper")) -> list:
    """The main runs: every [suite] arm x split x system x method, default parameters
    (overridden by ``[comparison.params]``)."""
    suite = cfg["suite"]
    params_of = cfg["comparison"].get("params", {})
    jobs = []
    for arm in suite["arms"]:
        systems = suite["arm"][arm].get("systems", suite["systems"])
        for split in splits:
            for sc in scenarios(cfg, arm, split):
                for system in systems:
                    for name, params in method_specs(suite, params_of):
                        if system in methods.entry(name).systems:
                            jobs.append((sc, name, params, system, None, None))
    return jobs


def pareto_jobs(cfg: dict[str, Any], split: str = "evaluation") -> list:
    """Each method of ``[comparison.sweeps]`` swept over its own parameter on the paper arm's
    ``split``, known system (``suite.pareto_methods`` selects which; empty: all swept)."""
    suite = cfg["suite"]
    params_of = cfg["comparison"].get("params", {})
    sweeps = cfg["comparison"].get("sweeps", {})
    chosen = suite.get("pareto_methods") or list(sweeps)
    jobs = []
    for sc in scenarios(cfg, suite["pareto_arm"], split):
        for name in chosen:
            for key, values in sweeps.get(name, {}).items():
                for v in values:
                    jobs.append((sc, name, {**params_of.get(name, {}), key: v}, "known", key, v))
    return jobs


def run_count(cfg: dict[str, Any], splits: Iterable[str] = ("evaluation", "paper"),
              pareto: bool = True) -> int:
    """How many runs :func:`run_suite` makes (a progress line's total)."""
    n = len(suite_jobs(cfg, splits))
    return n + (len(pareto_jobs(cfg)) if pareto and cfg["suite"].get("pareto", True) else 0)


def run_suite(cfg: dict[str, Any], splits: Iterable[str] = ("evaluation", "paper"),
              pareto: bool = True, log: Callable[[str], None] | None = None,
              progress: Callable[[int], None] | None = None
              ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(runs, pareto runs) of the configured suite; both frames have :data:`RUN_COLUMNS`.
    ``progress(i)`` is called after every run (main runs, then the Pareto runs)."""
    suite = cfg["suite"]
    for name in suite["methods"]:   # a name or a spec name:param=value (its values checked)
        methods.get(name) if ":" in name else methods.entry(name)
    unknown, samples = dict(cfg["unknown"]), int(suite["deviation_samples"])
    t = time.perf_counter()
    runs = run_runs(suite_jobs(cfg, splits), unknown, samples, progress)
    if log:
        log(f"  suite: {len(runs)} runs in {time.perf_counter() - t:.1f} s")
    par = pd.DataFrame(columns=RUN_COLUMNS)
    if pareto and suite.get("pareto", True):
        t = time.perf_counter()
        par = run_runs(pareto_jobs(cfg), unknown, samples, progress)
        if log:
            log(f"  suite Pareto sweeps: {len(par)} runs in {time.perf_counter() - t:.1f} s")
    return runs, par

