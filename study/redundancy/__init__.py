"""The redundancy section: secondary objectives resolved by each formulation (see docs/redundancy.md).

``python -m study.redundancy --out reports/redundancy`` computes it; :func:`render` returns its
Markdown for index.md from the committed files.
"""

from .section import render

__all__ = ["render"]
