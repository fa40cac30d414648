"""index.md's robustness section (:mod:`study.robustness`), from the tables this run computed."""

from __future__ import annotations

from study.index import IndexContext

from . import index_section


def render(ctx: IndexContext) -> str | None:
    """The robustness section, or None when the stage did not run."""
    return index_section(ctx.tables) or None
