"""One colour, marker and line style per method, shared by every figure of the study.

A method label is ``name`` or ``name:param=value...`` (as the sweep and the CLI write it).
Each registered name has a fixed colour and marker; a label with parameters keeps its
method's colour but gets its own marker and dash, so two variants of one method in one
figure stay apart.  Unknown names get a colour and marker from a fixed hash (CRC-32 of the
name), the same in every figure and run.  The things that are not methods (target, start,
straight line, arm) have fixed styles too (:data:`TARGET`, :data:`START`, :data:`LINE`).
"""

from __future__ import annotations

import zlib

#: a fixed colour per method name (matplotlib's tab10/tab20 colours)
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
    "corridor-line": "#bcbd22",
    "kernel-lm": "#843c39",
    "kernel-newton": "#393b79",
}
#: a fixed marker per method name (a method keeps it in every figure)
MARKERS: dict[str, str] = {
    "newton-const": "o", "newton-adaptive": "s", "qp-osqp": "^", "qp-casadi": "v",
    "nlp-casadi": "D", "dls": "P", "lm": "X", "corridor-qp": "*", "pink": "h", "rtb-lm": "p",
    "corridor-line": "d", "kernel-lm": "<", "kernel-newton": ">",
}
_FALLBACK = ["#aec7e8", "#ffbb78", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#c7c7c7",
             "#dbdb8d", "#9edae5", "#637939", "#8c6d31"]
_MARKERS = ["o", "s", "^", "D", "v", "P", "X", "<", ">", "*"]
_DASHES = ["-", "--", "-.", ":"]

#: styles of what is not a method (matplotlib keywords)
TARGET = {"color": "k", "marker": "*", "s": 140, "zorder": 5}
START = {"color": "k", "marker": "o", "s": 40, "facecolors": "none", "zorder": 5}
LINE = {"color": "k", "linestyle": (0, (4, 3)), "linewidth": 1.3}


def _hash(text: str) -> int:
    return zlib.crc32(text.encode())


def style(label: str) -> dict[str, str]:
    """``color``, ``marker`` and ``linestyle`` for a method label (matplotlib keywords)."""
    name, _, params = label.partition(":")
    color = COLORS.get(name) or _FALLBACK[_hash(name) % len(_FALLBACK)]
    marker = MARKERS.get(name) or _MARKERS[_hash(name) % len(_MARKERS)]
    if not params:
        return {"color": color, "marker": marker, "linestyle": "-"}
    k = _hash(params)
    others = [m for m in _MARKERS if m != marker]
    return {"color": color, "marker": others[k % len(others)],
            "linestyle": _DASHES[1 + k % (len(_DASHES) - 1)]}
