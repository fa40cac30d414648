"""Following a path in a control loop: differential IK tick by tick within joint limits.

>>> from methods import track
>>> arm = models.load_arm("panda")                          # doctest: +SKIP
>>> res = track.track(arm, track.circle(arm), dt=1e-3)      # doctest: +SKIP
>>> res.rms_error, res.violations, res.tick_percentile(50)  # doctest: +SKIP

:mod:`.path` (the path type and its generators), :mod:`.limits` (the per-tick box),
:mod:`.formulations` (pinv, dls, qp, lookahead, corridor, kernel), :mod:`.mpc` (the
receding-horizon plan), :mod:`._jit` / :mod:`.compiled` (the
compiled tick), :mod:`.estimate` (online Jacobians on a plant), :mod:`.loop` (the loop),
:mod:`.pink_track` (pink at the same dt and limits, as a peer), :mod:`.result`.
"""

from __future__ import annotations

import sys
import types

from .errors import InvalidLimits, InvalidPath, InvalidTimeStep, UnknownFormulation
from .formulations import FORMULATIONS, Formulation, formulations, make, register_formulation
from . import mpc as _mpc  # noqa: F401 - registers the formulation 'mpc'
from .limits import Limits, step_box, violations
from .path import GENERATORS, Path, circle, figure_eight, joint_path, line, pose_path
from .result import STATUSES, TrackResult
from .loop import as_path, track


class _CallableModule(types.ModuleType):
    """This package, callable: ``methods.track(arm, path, dt=...)`` is :func:`track`."""

    def __call__(self, *args: object, **kwargs: object) -> TrackResult:
        return track(*args, **kwargs)  # type: ignore[arg-type]


sys.modules[__name__].__class__ = _CallableModule

__all__ = [
    "track", "TrackResult", "Path", "line", "circle", "figure_eight", "pose_path", "joint_path",
    "GENERATORS", "FORMULATIONS", "Formulation", "formulations", "make", "register_formulation",
    "Limits", "step_box", "violations", "InvalidPath", "InvalidLimits", "InvalidTimeStep",
    "UnknownFormulation", "STATUSES", "as_path",
]
