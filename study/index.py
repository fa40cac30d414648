"""reports/index.md: every table and figure, with the interpretation that produced them.

All numbers in the page are read from the tables the study has just computed, and the page
mentions only what this run computed.

The page is assembled from the sections in :data:`SECTIONS`, in that order.  Each entry names
its renderer by import path and this module imports none of them until the page is written:

- ``"module:function"``, a section of ``python -m study run``: ``function(ctx: IndexContext)
  -> str | None`` reads the tables of its stage from ``ctx.tables`` and returns None (or "")
  when the stage did not run;
- ``Committed("module")``, a committed run (made by its own command into ``reports/SLOT``):
  the module's ``render(folder: Path) -> str | None`` reads only the files in
  ``ctx.out / SLOT``; the section is left out when the module is not installed, the folder
  is absent or ``render`` returns None.

A new section plugs in with one line in :data:`SECTIONS`.
"""

from __future__ import annotations

import importlib
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .paper import is_paper_scenario
from .scenario import Scenario


@dataclass(frozen=True)
class Committed:
    """A committed run's section: ``module.render(ctx.out / slot)``."""

    module: str


#: index.md's sections, in page order: (slot, renderer) (module docstring)
SECTIONS: tuple[tuple[str, str | Committed], ...] = (
    ("title", "study.page:title"),
    ("suite", "study.suites.page:render"),
    ("headline", "study.page:headline"),
    ("guide", "study.guide:render"),
    ("config", "study.page:configuration"),
    ("interpretation", "study.paper.page:interpretation"),
    ("paper_tables", "study.paper.page:tables"),
    ("paper_figures", "study.paper.page:figures"),
    ("calibration", "study.paper.page:calibration"),
    ("comparison", "study.comparison.page:render"),
    ("robustness", "study.robustness.page:render"),
    ("redundancy", Committed("study.redundancy")),
    ("tracking", Committed("study.tracking")),
    ("reach", Committed("study.reach")),
    ("arms", "study.arms:render"),
    ("run_time", "study.page:run_time"),
)
#: the slots of index.md, in page order
SLOTS = tuple(slot for slot, _ in SECTIONS)


@dataclass
class IndexContext:
    """Everything a section may read: the run's config, scenario, tables and files."""

    out: Path
    cfg: dict[str, Any]
    default_cfg: dict[str, Any]
    source: str                      # "the embedded default config" or the user's file
    sc: Scenario
    runs: dict                       # (system, mode) -> study.paper.PaperRun
    tables: dict[str, Any]
    timings: dict[str, float]
    written: list[Path] = field(default_factory=list)

    @property
    def paper(self) -> bool:
        """The scenario is the paper's Section 4: compare with its tables."""
        return is_paper_scenario(self.cfg)

    @property
    def calibrated(self) -> bool:
        return "calibration_grid" in self.tables

    def wrote(self, name: str) -> bool:
        return any(p.name == name for p in self.written)


Renderer = Callable[[IndexContext], "str | None"]


def renderer(slot: str, sections: tuple[tuple[str, str | Committed], ...] = SECTIONS
             ) -> Renderer | None:
    """The function that renders ``slot`` (None for a committed run whose module is absent)."""
    where = dict(sections).get(slot)
    if where is None:
        raise ValueError(f"index slot {slot!r} is not one of {[s for s, _ in sections]}")
    if isinstance(where, Committed):
        if importlib.util.find_spec(where.module) is None:
            return None
        render = importlib.import_module(where.module).render

        def committed(ctx: IndexContext) -> str | None:
            folder = ctx.out / slot
            return render(folder) if folder.is_dir() else None
        return committed
    module, _, name = where.partition(":")
    return getattr(importlib.import_module(module), name)


def render_index(ctx: IndexContext, sections: tuple[tuple[str, str | Committed], ...] = SECTIONS
                 ) -> str:
    """The page: every section that has something to say, in the order of ``sections``."""
    parts = []
    for slot, _ in sections:
        render = renderer(slot, sections)
        text = render(ctx) if render else None
        if text:
            parts.append(text.rstrip() + "\n")
    return "\n".join(parts)


def write_index(ctx: IndexContext) -> Path:
    """Write ``ctx.out/index.md``; returns its path."""
    path = ctx.out / "index.md"
    path.write_text(render_index(ctx))
    return path
