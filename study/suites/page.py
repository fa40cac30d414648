"""index.md's scenario-suite section (:mod:`study.suites.report` writes its Markdown)."""

from __future__ import annotations

from study.index import IndexContext


def render(ctx: IndexContext) -> str | None:
    """The evaluation-split results of the scenario suites, or None when they did not run."""
    return ctx.tables.get("suite_section") or None
