"""The study's TOML configuration: the embedded default, merged with a user file, validated.

The whole merged config is validated before the study writes anything:

- an unknown section or key is an error that lists the valid ones;
- every value must have the type of the embedded default's value at that key (an int is
  accepted where the default is a float, never a bool; a float such as 2.7 is not an int;
  lists are checked element-wise, tables recursively), so a section another stage adds to
  ``default.toml`` is type-checked with no code here;
- the free tables (method parameters) are checked by the registry, whose errors list the
  valid names and say which type a parameter needs;
- specific checks: positive tolerances, integer iteration caps >= 1, known norms, stop tests
  and system kinds, vector lengths.

Every error names the file, the key, the expected type and the value.
"""

from __future__ import annotations

import copy
import importlib
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import methods
import methods.problem

DEFAULT_CONFIG = Path(__file__).with_name("default.toml")
#: each experiment's own checks of its section, ``check_config(cfg, source)``, named by import
#: path (imported when a config is validated, so this module imports none of them)
SECTION_CHECKS = {"robustness": "study.robustness:check_config",
                  "suite": "study.suites.suite:check_config"}


class ConfigError(ValueError):
    """A configuration file or value is invalid; the message names the file and the key."""


def _merge(base: dict[str, Any], override: dict[str, Any], where: str, source: str,
           free: set[str]) -> dict[str, Any]:
    """``base`` updated by ``override``.  Keys of ``override`` must exist in ``base``, except
    directly under a table in ``free`` (method names, method parameters): there a value
    replaces the default whole (an empty method table removes its default sweep), and the
    registry checks it later."""
    out = copy.deepcopy(base)
    for key, value in override.items():
        path = f"{where}.{key}" if where else key
        if where in free:
            out[key] = copy.deepcopy(value)
        elif key not in base:
            valid = ", ".join(sorted(base)) or "(none)"
            raise ConfigError(f"{source}: unknown key {path!r}; valid keys here are: {valid}")
        elif isinstance(value, dict) and isinstance(base[key], dict):
            out[key] = _merge(base[key], value, path, source, free)
        else:
            out[key] = value
    return out


FREE_TABLES = {"comparison.params", "comparison.sweeps", "paper.constant", "paper.controllable",
               "robustness.budgets"}


def load_config(path: str | Path | None = None) -> dict[str, Any]:
    """The default config, overridden by ``path`` (TOML) if given, validated."""
    with open(DEFAULT_CONFIG, "rb") as fh:
        cfg = tomllib.load(fh)
    cfg.setdefault("comparison", {}).setdefault("params", {})
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"config file not found: {p}")
        try:
            with open(p, "rb") as fh:
                user = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
        except UnicodeDecodeError as exc:
            raise ConfigError(f"{p}: not a UTF-8 text file (TOML must be UTF-8): {exc}") from exc
        cfg = _merge(cfg, user, "", str(p), FREE_TABLES)
    validate(cfg, str(path or DEFAULT_CONFIG), default=_default())
    return cfg


def _default() -> dict[str, Any]:
    with open(DEFAULT_CONFIG, "rb") as fh:
        cfg = tomllib.load(fh)
    cfg.setdefault("comparison", {}).setdefault("params", {})
    return cfg


#: element type of a list whose default is empty
LIST_ELEMENTS: dict[str, type] = {"comparison.methods": str}


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int):
        return "an integer"
    if isinstance(value, float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _fits(value: Any, like: Any) -> bool:
    """``value`` has the TOML type of the default ``like`` (int accepted for a float)."""
    if isinstance(like, bool):
        return isinstance(value, bool)
    if isinstance(like, float):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if isinstance(like, int):
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, type(like))


def check_types(cfg: dict[str, Any], default: dict[str, Any], source: str,
                where: str = "", free: set[str] = FREE_TABLES) -> None:
    """Every value of ``cfg`` has the type of ``default``'s value at the same key (recursively;
    list elements against the default's elements).  Free tables are left to the registry."""
    for key, value in cfg.items():
        path = f"{where}.{key}" if where else key
        if where in free or key not in default:
            continue
        like = default[key]
        if isinstance(like, dict):
            if not isinstance(value, dict):
                raise ConfigError(f"{source}: {path} must be a table, got {_kind(value)}: {value!r}")
            if path not in free:
                check_types(value, like, source, path, free)
            continue
        if isinstance(like, list):
            if not isinstance(value, list):
                elements = like or ([LIST_ELEMENTS[path]()] if path in LIST_ELEMENTS else [])
                hint = elements and any(_fits(value, e) for e in elements)
                raise ConfigError(f"{source}: {path} must be a list, got {_kind(value)}: {value!r}"
                                  + (f" (write [{value!r}])" if hint else ""))
            elements = like or ([LIST_ELEMENTS[path]()] if path in LIST_ELEMENTS else [])
            for i, v in enumerate(value):
                if elements and not any(_fits(v, e) for e in elements):
                    raise ConfigError(f"{source}: {path}[{i}] must be {_kind(elements[0])}, got "
                                      f"{_kind(v)}: {v!r}")
            continue
        if not _fits(value, like):
            raise ConfigError(f"{source}: {path} must be {_kind(like)}, got {_kind(value)}: {value!r}")


def method_params(spec: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """(name, params) of a ``{method = NAME, **params}`` table."""
    spec = dict(spec)
    name = spec.pop("method")
    return name, spec


def _positive(cfg: dict[str, Any], path: str, source: str) -> None:
    section, key = path.rsplit(".", 1)
    v = cfg[section][key]
    if not v > 0:
        raise ConfigError(f"{source}: {path} must be a positive number, got {v!r}")


def _at_least_one(v: Any, path: str, source: str) -> None:
    if not v >= 1:
        raise ConfigError(f"{source}: {path} must be an integer >= 1, got {v!r}")


def validate(cfg: dict[str, Any], source: str, default: dict[str, Any] | None = None) -> None:
    """The whole merged config: types against ``default`` (the embedded config), then method
    names and parameters against the registry (its errors list valid ones), then values."""
    if default is not None:
        check_types(cfg, default, source)
    sc = cfg["scenario"]
    if sc["norm"] not in methods.problem.NORMS:
        raise ConfigError(f"{source}: scenario.norm must be one of {sorted(methods.problem.NORMS)}, "
                          f"got {sc['norm']!r}")
    if sc["stop_test"] not in methods.problem.STOP_TESTS:
        raise ConfigError(f"{source}: scenario.stop_test must be one of "
                          f"{list(methods.problem.STOP_TESTS)}, got {sc['stop_test']!r}")
    for key in ("tol",):
        _positive(cfg, f"scenario.{key}", source)
    _at_least_one(sc["max_iter"], "scenario.max_iter", source)
    if len(sc["target"]) != 3:
        raise ConfigError(f"{source}: scenario.target must have 3 entries [m], got {sc['target']!r}")
    import models

    try:
        arm = models.load_arm(sc["arm"])
    except models.ModelError as exc:
        raise ConfigError(f"{source}: scenario.arm: {exc}") from exc
    if len(sc["q0_deg"]) != arm.dof:
        raise ConfigError(f"{source}: scenario.q0_deg must have {arm.dof} entries (arm "
                          f"{sc['arm']!r}), got {sc['q0_deg']!r}")
    unknown = cfg.get("unknown", {})
    try:
        methods.make_system(arm, "unknown", **unknown)
    except methods.MethodError as exc:
        raise ConfigError(f"{source}: [unknown]: {exc}") from exc
    for run in ("constant", "controllable"):
        spec = cfg["paper"][run]
        if "method" not in spec:
            raise ConfigError(f"{source}: paper.{run} needs a 'method' key")
        if not isinstance(spec["method"], str):
            raise ConfigError(f"{source}: paper.{run}.method must be a string, got {spec['method']!r}")
        name, params = method_params(spec)
        _method(name, params, f"paper.{run}", source)
    comp = cfg["comparison"]
    for name in comp["methods"]:   # a name or a spec name:param=value (methods.get takes both)
        _method(name, {}, "comparison.methods", source)
    for name, params in comp.get("params", {}).items():
        if not isinstance(params, dict):
            raise ConfigError(f"{source}: comparison.params.{name} must be a table, got {params!r}")
        _method(name, params, f"comparison.params.{name}", source)
    for name, sweeps in comp.get("sweeps", {}).items():
        if not isinstance(sweeps, dict):
            raise ConfigError(f"{source}: comparison.sweeps.{name} must be a table, got {sweeps!r}")
        valid = methods.parameters(name)  # unknown method -> lists the names
        bad = [k for k in sweeps if k not in valid]
        if bad:
            raise methods.UnknownParameter(name, bad, list(valid))
        for key, values in sweeps.items():
            if not isinstance(values, list):
                raise ConfigError(f"{source}: comparison.sweeps.{name}.{key} must be a list of "
                                  f"values, got {_kind(values)}: {values!r} (write [{values!r}])")
            for v in values:
                _method(name, {key: v}, f"comparison.sweeps.{name}.{key}", source)
    for kind in comp["systems"]:
        if kind not in ("known", "unknown", "broyden"):
            raise ConfigError(
                f"{source}: comparison.systems has {kind!r}; valid: known, unknown, broyden"
            )
    _validate_calibration(cfg.get("calibration", {}), source)
    _validate_arms(cfg.get("arms", {}), source)
    for section, where in SECTION_CHECKS.items():
        module, _, name = where.partition(":")
        if section in cfg:
            getattr(importlib.import_module(module), name)(cfg, source)


def _method(name: str, params: dict[str, Any], where: str, source: str) -> None:
    try:
        methods.get(name, **params)
    except methods.InvalidParameter as exc:
        raise ConfigError(f"{source}: {where}: {exc}") from exc


def _validate_calibration(cal: dict[str, Any], source: str) -> None:
    for key in ("stop_tols", "h_increments"):
        for v in cal.get(key, []):
            if not v > 0:
                raise ConfigError(f"{source}: calibration.{key} must hold positive numbers, got {v!r}")
    for v in cal.get("probes", []):
        if v == 0:
            raise ConfigError(f"{source}: calibration.probes must hold non-zero numbers, got {v!r}")
    if {"orbit_tol_start", "orbit_tol_stop", "orbit_tol_step"} <= set(cal):
        a, b, d = cal["orbit_tol_start"], cal["orbit_tol_stop"], cal["orbit_tol_step"]
        if not (0 < a <= b and d > 0):
            raise ConfigError(
                f"{source}: calibration needs 0 < orbit_tol_start <= orbit_tol_stop and "
                f"orbit_tol_step > 0, got {a!r}, {b!r}, {d!r}")


def _validate_arms(spec: dict[str, Any], source: str) -> None:
    import models

    from study.sweep.spec import MethodSpec, SweepError

    for name in spec.get("names", []):
        if name not in models.CATALOG:
            raise ConfigError(f"{source}: arms.names has {name!r}; catalog arms are: "
                              f"{', '.join(sorted(models.CATALOG))}")
    for key in ("targets", "max_iter"):
        if key in spec:
            _at_least_one(spec[key], f"arms.{key}", source)
    if "restarts" in spec and spec["restarts"] < 0:
        raise ConfigError(f"{source}: arms.restarts must be an integer >= 0, got {spec['restarts']!r}")
    if "seed" in spec and spec["seed"] < 0:
        raise ConfigError(f"{source}: arms.seed must be an integer >= 0, got {spec['seed']!r}")
    if "tol" in spec and not spec["tol"] > 0:
        raise ConfigError(f"{source}: arms.tol must be a positive number, got {spec['tol']!r}")
    unavailable = methods.unavailable()
    for raw in spec.get("methods", []):
        try:
            m = MethodSpec.parse(raw)
            if m.name not in unavailable:
                m.make()
                e = methods.entry(m.name)
                if "position" not in e.tasks or "known" not in e.systems:  # what the sweeps run
                    raise ConfigError(f"{source}: arms.methods has {raw!r}, which does not solve "
                                      f"position targets on the known system (tasks "
                                      f"{list(e.tasks)}, systems {list(e.systems)})")
        except (SweepError, methods.MethodError) as exc:
            raise ConfigError(f"{source}: arms.methods has {raw!r}: {exc}") from exc
