"""Solve one target on the Franka Panda: position only, then position and orientation (pose).

    python examples/solve_panda.py

The target is the forward kinematics of a configuration drawn within the joint limits, so it
is reachable.  ``methods.solve`` is the one-call API: it loads the arm by catalog name (once),
starts from start 0 of the seeded restart stream (``q0=None``: a configuration drawn uniformly
within the joint limits from ``seed``), restarts a failed attempt from the next starts of that
stream inside the call (``restarts=20`` more attempts of at most ``max_iter=30`` joint updates
each), keeps q within the limits, and says ``converged`` only when the returned q meets
``tol`` (and ``rot_tol`` for a pose) by its own forward-kinematics check.  A 4 x 4 matrix or a
``pinocchio.SE3`` as target makes the task a pose.  ``method=None`` is
``kernel-lm:w=0.1:clamp=true:polish=true:pose_stall_window=4:pose_stall_ratio=0.9``,
Levenberg-Marquardt compiled whole with numba (the first call compiles it once, saying so on
stderr; without numba ``solve`` warns and runs the Python ``lm`` with w = 0.1).  The second
solve names a Python method explicitly.
"""

from __future__ import annotations

import sys

import numpy as np

import methods
import models


def main() -> int:
    arm = models.load_arm("panda")                     # Pinocchio model of the URDF
    q_target = arm.random_configuration(np.random.default_rng(0))
    T = arm.placement(q_target)                        # end-frame pose at q_target (pinocchio.SE3)

    ok = True
    for task, target, method in (("position", T.translation, None),   # a 3-vector: position
                                 ("pose", T, "lm:w=0.1")):            # an SE3: pose
        res = methods.solve("panda", target, method=method, tol=1e-4, rot_tol=1e-3, seed=0)
        c = res.counts
        print(f"{task:8s} {res.method:10s} {res.status}: position error {res.error:.2e} m after "
              f"{c.joint_updates} joint / {c.jacobian_updates} Jacobian updates, "
              f"{c.restarts} restart(s), {1e3 * res.wall_time_s:.2f} ms")
        if task == "pose":
            R_end = arm.placement(res.q).rotation
            angle = np.degrees(np.arccos(np.clip((np.trace(T.rotation @ R_end.T) - 1) / 2, -1, 1)))
            print(f"         orientation error {angle:.3f} deg")
        ok &= res.converged and bool(np.all((res.q >= arm.lower) & (res.q <= arm.upper)))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
