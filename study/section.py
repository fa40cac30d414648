"""What one experiment of ``python -m study run`` hands back: a :class:`Section`."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class Section:
    """One experiment's results: its tables by name (pandas frames, or what its index section
    reads), the files it wrote (for MANIFEST.txt) and its seconds by stage (for the run-time
    section).  Its Markdown is written by the renderer named in :data:`study.index.SECTIONS`,
    which reads these tables."""

    name: str
    tables: dict[str, Any] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
