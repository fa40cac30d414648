"""``make_system``: a system of a named kind (known, unknown, broyden, nominal) on an arm.

Apart from :mod:`methods.system` so that it may import every kind, :mod:`methods.broyden`'s
included, without an import circle."""

from __future__ import annotations

from models import Arm, Plant
from models.plant import PlantError

from .broyden import BroydenSystem
from .errors import InvalidParameter
from .system import KnownSystem, NominalSystem, System, UnknownSystem

PLANT_PARAMS = ("noise", "seed", "rot_noise")


def make_system(arm: Arm, kind: str = "known", *, model: Arm | None = None,
                **params: float | str | None) -> System:
    """A fresh system of ``kind`` on ``arm``.

    ``known`` (:class:`KnownSystem`); ``unknown`` (:class:`UnknownSystem`), ``broyden``
    (:class:`methods.broyden.BroydenSystem`) and ``nominal`` (:class:`NominalSystem`, needs
    ``model=`` the nominal Arm) each on a new :class:`models.Plant` of ``arm`` (for nominal:
    the true arm).  Plant parameters: ``noise`` sigma [m] (0: exact), ``seed``,
    ``rot_noise`` [rad]; system parameters: ``repeats`` and the kind's own (``probe``,
    ``scheme``, ``refresh``).
    """
    kinds: dict[str, tuple[type, tuple[str, ...]]] = {
        "known": (KnownSystem, ()),
        "unknown": (UnknownSystem, ("probe", "scheme", "repeats") + PLANT_PARAMS),
        "broyden": (BroydenSystem, ("probe", "scheme", "refresh", "repeats") + PLANT_PARAMS),
        "nominal": (NominalSystem, ("repeats",) + PLANT_PARAMS),
    }
    if kind not in kinds:
        raise InvalidParameter(f"system kind {kind!r} is not one of {list(kinds)}")
    cls, valid = kinds[kind]
    bad = sorted(set(params) - set(valid))
    if bad:
        raise InvalidParameter(
            f"{kind}-system parameter(s) {bad}; valid parameters are: {list(valid) or 'none'}"
        )
    if kind == "nominal" and model is None:
        raise InvalidParameter("the nominal system needs model= the nominal models.Arm")
    if kind != "nominal" and model is not None:
        raise InvalidParameter(f"model= is a parameter of the nominal system only, not of {kind!r}")
    if kind == "known":
        return cls(arm)
    plant_kw = {k: params.pop(k) for k in PLANT_PARAMS if k in params}
    try:
        plant = Plant(arm, **plant_kw)
    except PlantError as exc:
        raise InvalidParameter(f"{kind} system: {exc}") from exc
    return cls(plant, model, **params) if kind == "nominal" else cls(plant, **params)
