"""Property test over random problems (hypothesis): every registered method, both stop tests.

On the paper's arm and panda, on every system a method supports, for random starts and
targets (reachable: the end point of a random configuration, or anywhere in a box around the
arm), tolerances and norms: a
``converged`` result has an error <= tol by an independent forward kinematics (a freshly
loaded arm), its q is finite whatever the status, and its counts match its trace.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import methods
import models

ARMS = {name: models.load_arm(name) for name in ("paper", "panda")}     # what the methods use
JUDGE = {name: models.load_arm(name) for name in ("paper", "panda")}    # independent FK
NORMS = {"2": 2, "1": 1, "inf": np.inf}
# every registered method; rtb-lm cannot represent the paper arm (mimic joints)
CASES = [(m, a) for m in methods.available() for a in ARMS if not (m == "rtb-lm" and a == "paper")]


def _check(res: methods.IKResult, problem: methods.Problem, arm_name: str, external: bool) -> None:
    assert np.all(np.isfinite(res.q)), (res.status, res.message)
    if res.converged:
        e = float(np.linalg.norm(problem.target - JUDGE[arm_name].fk(res.q), NORMS[problem.norm]))
        assert e <= problem.tol, (res.status, e, problem.tol, res.message)
    if external and res.method == "rtb-lm":   # ik_LM exposes no trace (see methods.peers)
        return
    moves = int(np.sum(np.any(np.diff(res.trace_q, axis=0) != 0, axis=1)))
    assert res.counts.joint_updates == len(res.trace_q) - 1 == moves
    if res.method not in ("nlp-casadi", "nlp-secondary"):   # IPOPT's count is its own (docstrings)
        assert res.counts.jacobian_updates == int(res.trace_renewed.sum())
    assert res.counts.secant_updates == int(res.trace_secant.sum())
    assert res.counts.observations >= 1 + res.counts.joint_updates
    assert np.allclose(res.trace_q[-1], res.q) and np.allclose(res.trace_r[-1], res.r)


@pytest.mark.parametrize("name,arm_name", CASES)
@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), reachable=st.booleans(),
       tol=st.sampled_from([1e-2, 1e-4, 1e-6]), norm=st.sampled_from(sorted(NORMS)),
       limits=st.booleans(), kind=st.sampled_from(["known", "unknown", "broyden"]))
def test_converged_results_are_honest(name, arm_name, seed, reachable, tol, norm, limits, kind):
    arm = ARMS[arm_name]
    rng = np.random.default_rng(seed)
    q0 = arm.random_configuration(rng)
    target = arm.fk(arm.random_configuration(rng)) if reachable else rng.uniform(-1.5, 1.5, 3) * (
        6.0 if arm_name == "paper" else 1.0)
    entry = methods.entry(name)
    kind = kind if kind in entry.systems else "known"
    method = methods.get(name)
    for stop_test in ("before_step", "after_step"):
        problem = methods.Problem(q0, target, tol=tol, norm=norm, stop_test=stop_test,
                                  max_iter=200, enforce_limits=limits)
        res = method.solve(problem, methods.make_system(arm, kind))
        _check(res, problem, arm_name, entry.external)
        if kind == "unknown":   # every finite-difference Jacobian costs n probe observations
            c = res.counts
            assert c.observations >= 1 + c.joint_updates + arm.dof * c.jacobian_updates
