"""The target forms :func:`methods.solve` takes, as (position [m], rotation or None).

Forms: a 3-vector (list, tuple or array of real numbers) for the position task; a 4 x 4
homogeneous matrix, a ``pinocchio.SE3`` or a spatialmath ``SE3`` (their rotation is the target
orientation) for the pose task; and, with any of them, ``rotation=`` a 3 x 3 rotation matrix
(an array, a ``pinocchio.SE3`` or a spatialmath ``SO3`` / ``SE3``, whose rotation is taken).

Two readers of the same forms:

- the fast path's, inside :class:`methods.kernel.methods.FastKernel`'s call: the common forms
  (a float64 array, a list or tuple of 3 real numbers, a float64 4 x 4 matrix, a
  ``pinocchio.SE3``, a spatialmath ``SE3``; ``rotation=`` a float64 3 x 3 array) written
  straight into the target vector the compiled call takes, checking only types and shapes
  (the compiled call checks finiteness and the rotation itself); anything else goes to
  the full path;
- :func:`parse_target`, the full path: every form, every entry validated (real numbers only:
  no bool, complex, string or object entries; finite; a proper rotation), each refusal an
  :class:`InvalidProblem` that names the problem.

Both give the same position and rotation for the same input, so a call gives the same result
whichever path it takes (tested for every form: ``tests/test_solve_inputs.py``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import InvalidProblem

_FORMS = "a 3-vector, a 4 x 4 homogeneous matrix, a pinocchio.SE3 or a spatialmath SE3"


def _spatialmath(x: Any) -> np.ndarray | None:
    """The matrix of a spatialmath pose object holding one value (``SE3``: 4 x 4, ``SO3``:
    3 x 3), else None (spatialmath is not imported for this: the type's module is read)."""
    t = type(x)
    if not t.__module__.startswith("spatialmath"):
        return None
    try:
        data = x.data   # the list of its matrices
        if len(data) != 1:
            raise InvalidProblem(f"a spatialmath {t.__name__} holding {len(data)} values was given; "
                                 f"give one pose")
        return np.asarray(data[0])
    except (AttributeError, TypeError):
        return None


def real_array(what: str, value: Any) -> np.ndarray:
    """``value`` as a new float array; strings, bools, complex numbers, object entries and
    ragged nesting are refused with an :class:`InvalidProblem` naming ``what``."""
    if isinstance(value, (str, bytes)):
        raise InvalidProblem(f"{what} must be real numbers, got the string {value!r}")
    try:
        a = np.asarray(value)
    except (ValueError, TypeError) as exc:
        raise InvalidProblem(f"{what} must be real numbers, got {value!r}: {exc}") from exc
    if a.dtype.kind == "O" and all(type(v) is int for v in a.flat):   # ints beyond int64
        try:
            return np.array(a, dtype=float)
        except OverflowError as exc:
            raise InvalidProblem(f"{what}: an integer beyond the float range: {value!r}") from exc
    if a.dtype.kind not in "iuf":
        kinds = {"b": "bool", "c": "complex", "O": "object", "U": "string", "S": "bytes"}
        raise InvalidProblem(f"{what} must be real numbers, got {kinds.get(a.dtype.kind, str(a.dtype))} "
                             f"entries (dtype {a.dtype}): {value!r}")
    return np.array(a, dtype=float)


def rotation_matrix(R: Any, what: str) -> np.ndarray:
    """A validated 3 x 3 rotation matrix (R^T R = I to 1e-6, det R > 0)."""
    R = real_array(what, R)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InvalidProblem(f"{what} must be a finite 3 x 3 rotation matrix, got shape {R.shape}")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) <= 0:
        raise InvalidProblem(f"{what} is not a rotation matrix (R^T R != I or det R <= 0): {R.tolist()}")
    return R


def _rotation_of(rotation: Any) -> Any:
    """The 3 x 3 matrix of a ``rotation=`` argument in any of its forms."""
    if isinstance(rotation, pin.SE3):
        return rotation.rotation
    A = _spatialmath(rotation)
    if A is not None:
        return A[:3, :3]
    return rotation


def parse_target(target: Any, rotation: Any = None) -> tuple[np.ndarray, np.ndarray | None]:
    """(position [m], rotation or None) from any target form (see the module docstring) and
    an optional ``rotation``; a rotation given twice must agree.  Raises
    :class:`InvalidProblem` naming what is wrong."""
    R_t = None
    if isinstance(target, pin.SE3):
        p = np.array(target.translation, float)
        R_t = rotation_matrix(target.rotation, "target rotation (SE3)")
    else:
        A = _spatialmath(target)
        T = real_array(f"target ({_FORMS})", target if A is None else A)
        if T.shape == (3,):
            p = T
        elif T.shape == (4, 4):
            if not np.allclose(T[3], [0, 0, 0, 1]):
                raise InvalidProblem(f"target 4 x 4 matrix must be homogeneous (last row 0 0 0 1), "
                                     f"got last row {T[3].tolist()}")
            p, R_t = T[:3, 3].copy(), rotation_matrix(T[:3, :3], "target rotation (4 x 4 matrix)")
        else:
            raise InvalidProblem(f"target must be {_FORMS}, got an array of shape {T.shape}")
    if not all(math.isfinite(v) for v in p.tolist()):
        raise InvalidProblem(f"target position has non-finite entries: {p.tolist()}")
    if rotation is not None:
        R = rotation_matrix(_rotation_of(rotation), "rotation")
        if R_t is not None and np.abs(R - R_t).max() > 1e-9:
            raise InvalidProblem("a rotation is given twice and they differ: by `rotation` and by "
                                 "the target's own (4 x 4 or SE3); give one")
        R_t = R
    return p, R_t
