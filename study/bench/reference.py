"""The bench's timing reference: one target as every row gets it (:class:`Case`), the Robotics
Toolbox's C++ ``ik_LM`` as a one-call solver (:func:`_ik_lm`) and the machine line each table
prints (:func:`machine`)."""

from __future__ import annotations

import os
import platform
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

import models


@dataclass
class Case:
    """One target of one (arm, task): what every row is given."""

    target: np.ndarray          # [m]
    rotation: np.ndarray | None
    q0: np.ndarray
    Tep: np.ndarray             # the 4 x 4 target for ik_LM
    seed: int
    q0_rtb: np.ndarray | None = None   # q0 in the toolbox's joint order (made outside the clock)


def machine() -> str:
    """CPU model, logical cores and load average (the bench shares the machine)."""
    model = platform.processor() or "unknown cpu"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = "n/a"
    if hasattr(os, "getloadavg"):
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{model}, {os.cpu_count()} logical cores, load average {load}"


def _ik_lm(arm: models.Arm, restarts: int, max_iter: int, tol: float, rot_tol: float,
           pose: bool) -> tuple[Callable[[Case], np.ndarray], str]:
    """A one-call ``ik_LM`` solver on ``arm`` returning user-order q, or why it cannot run."""
    from methods.peers import _rtb_chain  # the peers' own ETS, joint permutation, continuous joints

    ets, perm, continuous = _rtb_chain(arm, "rtb-lm")
    if pose:
        wr = (tol / rot_tol) ** 2
        mask = np.array([1.0, 1.0, 1.0, wr, wr, wr])
    else:
        mask = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    tol_E = 0.5 * tol ** 2

    def call(case: Case) -> Any:
        return ets.ik_LM(case.Tep, q0=case.q0_rtb, ilimit=max_iter, slimit=restarts + 1, tol=tol_E,
                         mask=mask, joint_limits=True, k=1.0, method="chan")

    def to_user(sol: Any) -> np.ndarray:
        q = np.empty(arm.dof)
        q[perm] = sol.q
        if continuous.size:
            q[continuous] = (q[continuous] + np.pi) % (2 * np.pi) - np.pi
        return q

    call.to_user = to_user  # type: ignore[attr-defined]
    call.perm = perm  # type: ignore[attr-defined]
    return call, ""
