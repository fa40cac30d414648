"""Solve one target on the Franka Panda: position only, then position and orientation (pose).

    python examples/solve_panda.py

The target is the forward kinematics of a configuration drawn within the joint limits, so it
is reachable; the first start is the middle of the joint ranges, and a failed attempt is
restarted from a random configuration (up to 20 times, as the study's sweeps do); limits
are enforced.  A method is
selected by its registered name and parameters (``methods.available()`` lists them).
"""

from __future__ import annotations

import sys

import numpy as np

import methods
import models


def main() -> int:
    arm = models.load_arm("panda")                     # Pinocchio model of the URDF
    rng = np.random.default_rng(0)
    q_target = arm.random_configuration(rng)
    T = arm.placement(q_target)                        # end-frame pose at q_target
    q0 = (arm.lower + arm.upper) / 2                    # start: middle of the joint ranges
    system = methods.make_system(arm, "known")         # analytic Jacobian from Pinocchio
    solver = methods.get("lm", w=0.1)                  # Levenberg-Marquardt, weight 0.1

    ok = True
    for task, R in (("position", None), ("pose", T.rotation)):
        start = q0
        for attempt in range(21):
            problem = methods.Problem(start, T.translation, tol=1e-4, max_iter=100,
                                      enforce_limits=True, target_rotation=R, rot_tol=1e-3)
            res = solver.solve(problem, system, task)
            if res.converged:
                break
            start = arm.random_configuration(rng)      # restart from a random configuration
        c = res.counts
        print(f"{task:8s} {res.status} (attempt {attempt + 1}): position error {res.error:.2e} m "
              f"after {c.joint_updates} joint / {c.jacobian_updates} Jacobian updates, "
              f"{1e3 * res.wall_time_s:.2f} ms")
        if task == "pose":
            R_end = arm.placement(res.q).rotation
            angle = np.degrees(np.arccos(np.clip((np.trace(R @ R_end.T) - 1) / 2, -1, 1)))
            print(f"         orientation error {angle:.3f} deg")
        ok &= res.converged and bool(np.all((res.q >= arm.lower) & (res.q <= arm.upper)))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
