"""The study's TOML configuration: the embedded default, merged with a user file, validated.

An unknown section or key is an error that lists the valid ones; method names and
parameters are checked against the registry, whose errors list the valid names.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

import methods

DEFAULT_CONFIG = Path(__file__).with_name("default.toml")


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


FREE_TABLES = {"comparison.params", "comparison.sweeps", "paper.constant", "paper.controllable"}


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
        cfg = _merge(cfg, user, "", str(p), FREE_TABLES)
    validate(cfg, str(path or DEFAULT_CONFIG))
    return cfg


def method_params(spec: dict[str, Any]) -> tuple[str, dict[str, Any]]:
    """(name, params) of a ``{method = NAME, **params}`` table."""
    spec = dict(spec)
    name = spec.pop("method")
    return name, spec


def validate(cfg: dict[str, Any], source: str) -> None:
    """Check method names and parameters against the registry (its errors list valid ones)."""
    for run in ("constant", "controllable"):
        spec = cfg["paper"][run]
        if "method" not in spec:
            raise ConfigError(f"{source}: paper.{run} needs a 'method' key")
        name, params = method_params(spec)
        methods.get(name, **params)
    comp = cfg["comparison"]
    for name in comp["methods"]:
        methods.entry(name)
    for table in ("params", "sweeps"):
        for name, params in comp.get(table, {}).items():
            valid = methods.parameters(name)  # unknown method -> lists the names
            bad = [k for k in params if k not in valid]
            if bad:
                raise methods.UnknownParameter(name, bad, list(valid))
    for kind in comp["systems"]:
        if kind not in ("known", "unknown", "broyden"):
            raise ConfigError(
                f"{source}: comparison.systems has {kind!r}; valid: known, unknown, broyden"
            )
