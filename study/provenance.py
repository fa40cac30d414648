"""What a run was made from: the resolved config as TOML, its hash, its differences from the
embedded default.

``index.md`` names the hash and links the copy ``config.toml`` that the run writes beside it;
``python -m study run --config config.toml`` reproduces the run.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from pathlib import Path
from typing import Any

_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(k: str) -> str:
    return k if _BARE.match(k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)   # a JSON string is a valid TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def toml_dumps(cfg: dict[str, Any]) -> str:
    """``cfg`` (nested tables of scalars and lists) as TOML text that ``tomllib`` reads back
    to an equal dict."""
    lines: list[str] = []

    def table(d: dict[str, Any], path: list[str]) -> None:
        scalars = {k: v for k, v in d.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in d.items() if isinstance(v, dict)}
        if path and (scalars or not subs):
            lines.append("[" + ".".join(_key(p) for p in path) + "]")
        for k, v in scalars.items():
            lines.append(f"{_key(k)} = {_value(v)}")
        if path and (scalars or not subs):
            lines.append("")
        for k, v in subs.items():
            table(v, path + [k])

    table(cfg, [])
    return "\n".join(lines).rstrip() + "\n"


def config_hash(cfg: dict[str, Any]) -> str:
    """SHA-256 (first 12 hex digits) of the config's canonical JSON (sorted keys)."""
    text = json.dumps(cfg, sort_keys=True, default=list, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):   # an empty table adds no key
            out |= _flat(v, path)
        else:
            out[path] = v
    return out


def config_diff(cfg: dict[str, Any], default: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(dotted key, value, default value) for every key where ``cfg`` differs from
    ``default``; a key absent on one side has the value ``None`` there."""
    a, b = _flat(cfg), _flat(default)
    return [(k, a.get(k), b.get(k)) for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]


def write_config(out: Path, cfg: dict[str, Any], name: str = "config.toml") -> Path:
    """Write the resolved config as ``out/name`` (with its hash in a comment); returns the path."""
    path = out / name
    path.write_text(f"# the resolved config of this run (sha256 {config_hash(cfg)}); "
                    "python -m study run --config config.toml reproduces it\n\n" + toml_dumps(cfg))
    return path
