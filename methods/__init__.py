"""IK methods, selected by registered name.

Every method solves a :class:`Problem` on a :class:`System` (known: analytic Jacobian from
Pinocchio; unknown: Jacobian estimated from observations) and returns an
:class:`IKResult` with status, final q and error, trace and counts.

>>> import methods
>>> methods.available()            # doctest: +SKIP
>>> m = methods.get("newton-const", h=0.005)
"""

from . import (  # noqa: F401  (registration)
    corridor_line, corridor_qp, dls, lm, newton_adaptive, newton_const, nlp_casadi, qp_casadi, qp_osqp,
)
from . import hqp, nlp_secondary, nullspace, pink_posture, qp_posture, sns, task_priority  # noqa: F401,E402
from . import qp_posture_casadi  # noqa: F401,E402  (the weighted QP in CasADi)
from . import peers  # noqa: F401,E402  (external peers: pink, rtb-lm)
from . import kernel  # noqa: F401,E402  (compiled kernel methods, or unavailable with the reason)
from . import kernel_nullspace  # noqa: F401,E402  (the kernel with a null-space term)
from . import track  # noqa: F401,E402  (following a path tick by tick: methods.track.track)
from .base import Method, pinv_step
from .errors import (
    InvalidParameter, InvalidProblem, MethodError, MethodUnavailable, OutOfReach, UnknownMethod,
    UnknownParameter, UnsupportedTask,
)
from .problem import Problem
from .registry import available, entry, get, parameters, register, register_unavailable, unavailable
from .result import IKResult, Status
from .secondary import Secondary
from .solve import solve
from .batch import BatchResult, row_seed, solve_many  # noqa: E402
from .system import (
    Counts, InvalidObservation, KnownSystem, NominalSystem, PlantSystem, System, ToleranceBelowNoise,
    UnknownSystem,
)
from .system_kinds import make_system

__all__ = [
    "available", "get", "register", "register_unavailable", "unavailable", "parameters",
    "entry", "Method", "Problem", "IKResult", "Status", "Counts", "System", "KnownSystem",
    "UnknownSystem", "NominalSystem", "PlantSystem", "InvalidObservation", "ToleranceBelowNoise",
    "make_system", "pinv_step", "MethodError", "UnknownMethod",
    "UnknownParameter", "InvalidParameter", "InvalidProblem", "UnsupportedTask",
    "MethodUnavailable", "OutOfReach", "solve", "Secondary", "solve_many", "BatchResult", "row_seed",
]
