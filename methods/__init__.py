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

#: imported at their first use, not by ``import methods`` (a program that only calls
#: ``methods.solve`` does not pay for them): name -> the submodule it comes from
_LAZY = {"track": ".track", "batch": ".batch", "BatchResult": ".batch", "row_seed": ".batch",
         "solve_many": ".batch"}


def __getattr__(name: str) -> object:
    """``methods.track`` (following a path tick by tick) and ``methods.solve_many`` (many
    targets in one call, with ``BatchResult`` and ``row_seed``), imported at the first read."""
    where = _LAZY.get(name)
    if where is None:
        raise AttributeError(f"module 'methods' has no attribute {name!r}")
    import importlib

    module = importlib.import_module(where, __name__)
    value = module if where == "." + name else getattr(module, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
