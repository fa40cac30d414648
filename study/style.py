"""One colour, marker and line style per method, shared by every figure of the study.

A method label is ``name`` or ``name:param=value...`` (as the sweep and the CLI write it).
Each registered name has a fixed colour; a label with parameters keeps its method's colour
family but gets its own marker and dash, so two variants of one method in one figure stay
apart.  Unknown names get a colour from a fixed hash, the same in every figure and run.
"""

from __future__ import annotations

import zlib

#: a fixed colour per method name (matplotlib's tab20 colours)
COLORS: dict[str, str] = {
    "newton-const": "#1f77b4",
    "newton-adaptive": "#d62728",
    "qp-osqp": "#2ca02c",
    "qp-casadi": "#98df8a",
    "nlp-casadi": "#9467bd",
    "dls": "#8c564b",
    "lm": "#ff7f0e",
    "corridor-qp": "#17becf",
    "pink": "#e377c2",
    "rtb-lm": "#7f7f7f",
}
_FALLBACK = ["#aec7e8", "#ffbb78", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#c7c7c7",
             "#dbdb8d", "#9edae5", "#bcbd22", "#393b79", "#637939", "#8c6d31", "#843c39"]
_MARKERS = ["o", "s", "^", "D", "v", "P", "X", "<", ">", "*"]
_DASHES = ["-", "--", "-.", ":"]


def _hash(text: str) -> int:
    return zlib.crc32(text.encode())


def style(label: str) -> dict[str, str]:
    """``color``, ``marker`` and ``linestyle`` for a method label (matplotlib keywords)."""
    name, _, params = label.partition(":")
    color = COLORS.get(name) or _FALLBACK[_hash(name) % len(_FALLBACK)]
    if not params:
        return {"color": color, "marker": "o", "linestyle": "-"}
    k = _hash(params)
    return {"color": color, "marker": _MARKERS[1 + k % (len(_MARKERS) - 1)],
            "linestyle": _DASHES[1 + k % (len(_DASHES) - 1)]}
