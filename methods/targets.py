"""The target forms :func:`methods.solve` takes, as (position [m], rotation or None).

Forms: a 3-vector (list, tuple or array of real numbers) for the position task; a 4 x 4
homogeneous matrix, a ``pinocchio.SE3`` or a spatialmath ``SE3`` (their rotation is the target
orientation) for the pose task; and, with any of them, ``rotation=`` a 3 x 3 rotation matrix
(an array, a ``pinocchio.SE3`` or a spatialmath ``SO3`` / ``SE3``, whose rotation is taken).

Two readers of the same forms:

- :func:`fast_target`, for the fast path: the common forms converted in a few hundred
  nanoseconds to what the compiled call takes (a C-contiguous float64 3-vector and a float64
  3 x 3 array or None), checking only types and shapes (the compiled call checks finiteness
  and the rotation itself); anything else gives None, and the caller takes the full path;
- :func:`parse_target`, the full path: every form, every entry validated (real numbers only:
  no bool, complex, string or object entries; finite; a proper rotation), each refusal an
  :class:`InvalidProblem` that names the problem.

Both give the same position and rotation for the same input, so a call gives the same result
whichever path it takes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pinocchio as pin

from .errors import InvalidProblem

_F64 = np.dtype(np.float64)
_ndarray = np.ndarray
_SE3 = pin.SE3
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


def fast_target(target: Any, rotation: Any) -> tuple[np.ndarray, np.ndarray | None] | None:
    """(p, R) for the fast path from the common forms, or None (the full path decides).

    p: a float64 array of shape (3,), C-contiguous for the position task (for the pose task a
    view of the caller's matrix may be strided: the call copies p and R into one vector); R: a
    float64 array of shape (3, 3) or None.  Entries are not checked here: the compiled call
    refuses non-finite ones and a matrix that is not a rotation, and the full path then names
    the problem."""
    t = type(target)
    R = None
    if t is _ndarray:
        return _from_array(target, rotation)
    if t is list or t is tuple:
        if len(target) != 3:
            return None
        x, y, z = target
        if not (type(x) is float and type(y) is float and type(z) is float):
            for v in (x, y, z):   # real numbers only (a bool is an int: refused here, named later)
                if not (type(v) is float or type(v) is int or type(v) is np.float64):
                    return None
        p = np.array((x, y, z))
        if p.dtype is not _F64:
            if p.dtype.kind not in "iu":   # an int beyond int64 makes an object array
                return None
            p = p.astype(float)
    elif t is _SE3:
        if rotation is not None:
            return None
        p, R = target.translation, target.rotation
    elif rotation is None and t.__module__.startswith("spatialmath"):
        A = _spatialmath(target)
        return None if type(A) is not _ndarray else _from_array(A, None)
    else:
        return None
    if rotation is None:
        return p, R
    if type(rotation) is _ndarray and rotation.dtype is _F64 and rotation.shape == (3, 3):
        return p, rotation
    return None


def _from_array(target: np.ndarray, rotation: Any) -> tuple[np.ndarray, np.ndarray | None] | None:
    """:func:`fast_target` of an ndarray: a 3-vector, or a homogeneous 4 x 4 matrix."""
    if target.dtype is not _F64:
        return None
    shape = target.shape
    if shape == (4, 4):
        if rotation is not None:
            return None   # given twice: the full path compares them
        a, b, c, d = target[3].tolist()
        if not (a == 0.0 and b == 0.0 and c == 0.0 and d == 1.0):
            return None
        # strided views: the pose call copies p and R into one target vector
        return target[:3, 3], target[:3, :3]
    if shape != (3,):
        return None
    if rotation is None:
        return target, None
    if type(rotation) is _ndarray and rotation.dtype is _F64 and rotation.shape == (3, 3):
        return target, rotation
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
