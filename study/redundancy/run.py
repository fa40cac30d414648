"""Run the section: every formulation x objective on every scenario, one row per solve.

Per case (:mod:`study.redundancy.scenarios`): the baseline (``lm``, no secondary term), every
formulation that takes the case's task (``nlp-secondary``: position only) without a secondary
term (the priority check's reference), every formulation with
each objective, and the peer (``pink-posture``) with the posture objective, all on the known
system.  Every row carries every secondary measure, judged on the arm after the solve:

- ``posture_rad``: ||q - q_ref||_2 at the returned q;
- ``margin_final``: the smallest normalised distance to a joint limit at the returned q
  (:func:`methods.secondary.limit_margin`; 0.5 at mid-range);
- ``margin_path``: the smallest over the iterates after the start (q_1 .. q_K; the start itself is
  shared by every method and left out; q0 for a run with no update);
- ``manipulability``: sqrt(det(J J^T)) of the task Jacobian at the returned q;
- ``violations``: iterates outside the joint limits by more than 1e-9 (limits enforced; 0 else).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

import methods
from methods.secondary import Secondary, limit_margin, manipulability, posture_distance
from study.progress import Progress
from study.scenario import arm_named
from study.suites.suite import LIMIT_SLACK, limits_met

from .scenarios import Case, cases

DEFAULT_CONFIG = Path(__file__).with_name("default.toml")
NONE = "none"


def load(path: str | Path | None = None) -> dict[str, Any]:
    """The section's config (``default.toml`` beside this module unless ``path``)."""
    import tomllib

    with open(path or DEFAULT_CONFIG, "rb") as fh:
        return tomllib.load(fh)


def secondary_of(objective: str, case: Case) -> Secondary | None:
    if objective == NONE:
        return None
    if objective == "posture":
        return Secondary("posture", q_ref=np.array(case.q_ref))
    return Secondary(objective)


def measure(case: Case, res: methods.IKResult) -> dict[str, Any]:
    """The row's measures of one result (module docstring)."""
    arm = arm_named(case.arm)
    q = np.asarray(res.q, float)
    pose = case.rotation is not None
    J = arm.frame_jacobian(q) if pose else arm.jacobian(q)
    trace = np.asarray(res.trace_q, float)
    path = trace[1:] if len(trace) > 1 else trace
    lower, upper = arm.lower, arm.upper
    viol = 0
    if case.enforce_limits:
        viol = int(sum(not limits_met(arm, x) for x in trace))
    rot = float("nan")
    if pose:
        import pinocchio as pin

        T = arm.placement(q)
        rot = float(np.linalg.norm(pin.log3(np.array(case.rotation) @ T.rotation.T)))
    return {
        "posture_rad": posture_distance(q, np.array(case.q_ref)),
        "margin_final": limit_margin(q, lower, upper),
        "margin_path": min(limit_margin(x, lower, upper) for x in path),
        "manipulability": manipulability(J),
        "violations": viol,
        "error_m": float(np.linalg.norm(arm.fk(q) - np.array(case.target))),
        "rot_error_rad": rot,
        "success": bool(res.status is methods.Status.CONVERGED and
                        (not case.enforce_limits or limits_met(arm, q))),
    }


def jobs(cfg: dict[str, Any]) -> list[tuple[Case, str, dict[str, Any], str]]:
    """(case, method, params, objective) of every solve of the section."""
    n, frac = int(cfg["scenarios"]), float(cfg["q_ref_fraction"])
    out = []
    suites = [(a, "position") for a in cfg["arms"]] + [(a, "pose") for a in cfg["pose_arms"]]
    for arm, task in suites:
        for case in cases(arm, task, n, frac, split=cfg.get("split", "evaluation")):
            out.append((case, cfg["baseline"], {}, NONE))
            for name, params in cfg["formulations"].items():
                if task not in methods.entry(name).tasks:
                    continue
                for objective in [NONE] + list(cfg["objectives"]):
                    out.append((case, name, dict(params), objective))
            if cfg.get("peer") and "posture" in cfg["objectives"] and cfg["peer"] in methods.available():
                out.append((case, cfg["peer"], {}, NONE))
                out.append((case, cfg["peer"], {}, "posture"))
    return out


def run_one(case: Case, name: str, params: dict[str, Any], objective: str, max_iter: int
            ) -> dict[str, Any]:
    arm = arm_named(case.arm)
    problem = case.problem(secondary_of(objective, case), max_iter)
    t0 = time.perf_counter()
    res = methods.get(name, **params).solve(problem, methods.KnownSystem(arm))
    wall = time.perf_counter() - t0
    row = {"arm": case.arm, "task": case.task, "scenario": case.index, "seed": case.seed,
           "method": name, "objective": objective, "status": str(res.status),
           "tol_m": case.tol, **measure(case, res),
           "joint_updates": res.counts.joint_updates, "jacobian_updates": res.counts.jacobian_updates,
           "observations": res.counts.observations, "solver_calls": res.counts.solver_calls,
           "wall_s": wall}
    return row


def run(cfg: dict[str, Any], progress: bool = True) -> pd.DataFrame:
    """Every solve of the section as one row (seeded; the order does not change a number)."""
    todo = jobs(cfg)
    bar = Progress("redundancy", len(todo), enabled=progress)
    rows = []
    for case, name, params, objective in todo:
        rows.append(run_one(case, name, params, objective, int(cfg["max_iter"])))
        bar.step()
    bar.close()
    return pd.DataFrame(rows)


__all__ = ["run", "jobs", "load", "measure", "LIMIT_SLACK"]
