"""Every figure of a small run: labelled axes, no legend entry without drawn data, one colour
per method across figures (the colour of study.style.style)."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import matplotlib
import matplotlib.colors as mcolors
import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

import methods
from study import figures
from study.paper import calibration
from study.config import load_config
from study.paper import controllable_params
from study.paper import PAPER_TABLE2
from study.scenario import Scenario
from study.run import run_study
from study.style import style

from .conftest import SMALL_STAGES

matplotlib.use("Agg")

SMALL = """
[calibration]
stop_tols = [0.04]
probes = [1e-6, -0.3]
h_increments = [0.0009, 0.00095]
orbit_tol_start = 0.0104
orbit_tol_stop = 0.0112
orbit_tol_step = 0.0004
perturbations = [0.0, 0.05]

[comparison]
methods = ["newton-const", "newton-adaptive", "lm", "qp-osqp", "dls"]
systems = ["known"]

[comparison.sweeps.newton-const]
h = [0.05, 0.5]

[comparison.sweeps.lm]
w = [0.1, 1.0]

[arms]
names = ["panda"]
targets = 3
restarts = 2
methods = ["newton-const:h=1", "lm", "lm:w=0.1", "pink", "rtb-lm"]
""" + SMALL_STAGES


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> dict[str, Figure]:
    """Every figure the run saves, by file name (captured at savefig, before it is closed)."""
    cfg_path = tmp_path_factory.mktemp("cfg") / "small.toml"
    cfg_path.write_text(SMALL)
    out = tmp_path_factory.mktemp("run")
    figs: dict[str, Figure] = {}
    original = Figure.savefig

    def capture(self, fname, *args, **kwargs):
        figs[str(Path(fname).relative_to(out))] = self
        return original(self, fname, *args, **kwargs)

    Figure.savefig = capture
    try:
        cfg = load_config(cfg_path)
        # the calibration's figure from its grid alone: the other four calibration tables
        # (the slow part of the stage) draw nothing
        run_study(cfg, out, calibrate=False, log=lambda *_: None)
        grid = calibration.table2_grid(Scenario.from_config(cfg), cfg)
        p = controllable_params(cfg)
        figures.calibration_figure(grid, (p["h_increment"], p["orbit_tol"]),
                                   PAPER_TABLE2["known"], out / "calibration.png")
    finally:
        Figure.savefig = original
    return figs


EXPECTED = {"fig4.png", "fig5.png", "fig6.png", "fig7.png", "convergence.png", "calibration.png",
            "comparison_orbits.png", "suite/pareto.png", "arms/panda/success_vs_budget.png",
            "arms/panda/wall_time.png"}


def _data_axes(fig: Figure):
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def test_every_figure_is_rendered(rendered):
    assert EXPECTED <= set(rendered)


def _label(fig: Figure, ax, axis: str) -> str:
    """The axis label, or a shared sibling's (a shared axis is labelled once)."""
    text = getattr(ax, f"get_{axis}label")()
    if text or axis == "z":
        return text
    shared = getattr(ax, f"get_shared_{axis}_axes")()
    return next((getattr(o, f"get_{axis}label")() for o in _data_axes(fig)
                 if o is not ax and shared.joined(ax, o) and getattr(o, f"get_{axis}label")()),
                "")


def test_every_axis_has_a_label_with_a_unit(rendered):
    for name, fig in rendered.items():
        for ax in _data_axes(fig):
            axes = ["x", "y"] + (["z"] if hasattr(ax, "get_zlabel") else [])
            labels = [_label(fig, ax, a) for a in axes]
            for a, text in zip(axes, labels):
                assert text, f"{name}: an axis without a label"
                ticks = [t.get_text() for t in getattr(ax, f"get_{a}ticklabels")()]
                categorical = text == "method" and all(
                    t.partition(":")[0] in methods.available() for t in ticks)
                assert "[" in text or categorical, f"{name}: axis label {text!r} names no unit"


def _has_data(artist) -> bool:
    if not artist.get_visible():
        return False
    if isinstance(artist, Line2D):
        data = artist.get_data_3d() if hasattr(artist, "get_data_3d") else artist.get_data()
        drawn = artist.get_linestyle() not in ("None", "", " ") or artist.get_marker() not in (
            "None", "", " ", None)
        return drawn and len(np.atleast_1d(data[0])) > 0
    if isinstance(artist, PathCollection):
        offsets = getattr(artist, "_offsets3d", None)
        n = len(offsets[0]) if offsets is not None else len(artist.get_offsets())
        return n > 0
    if isinstance(artist, Patch):
        return artist.get_path().vertices.size > 0
    return True


def test_every_legend_entry_has_drawn_data(rendered):
    for name, fig in rendered.items():
        for ax in _data_axes(fig):
            if ax.get_legend() is None:
                continue
            handles, labels = ax.get_legend_handles_labels()
            assert len(handles) == len(ax.get_legend().get_texts()), name
            for h, label in zip(handles, labels):
                assert _has_data(h), f"{name}: legend entry {label!r} has no drawn data"


def _color(artist) -> str:
    if isinstance(artist, Line2D):
        return mcolors.to_hex(artist.get_color())
    if isinstance(artist, PathCollection):
        face = artist.get_facecolor()   # a hollow marker has none: its edge has the colour
        return mcolors.to_hex(face[0] if len(face) else artist.get_edgecolor()[0])
    return mcolors.to_hex(artist.get_facecolor())


def test_one_colour_per_method_across_figures(rendered):
    names = set(methods.available())
    seen: dict[str, set[str]] = defaultdict(set)
    where: dict[str, set[str]] = defaultdict(set)
    for fname, fig in rendered.items():
        for ax in _data_axes(fig):
            for artist in [*ax.lines, *ax.collections, *ax.patches]:
                label = artist.get_label().split(" ")[0]
                if label.partition(":")[0] in names:
                    seen[label].add(_color(artist))
                    where[label].add(fname)
    assert {"newton-const", "lm", "lm:w=0.1", "qp-osqp"} <= set(seen)
    assert len(where["lm"]) >= 3, where["lm"]     # orbits, pareto, the two sweep figures
    for label, colours in seen.items():
        assert colours == {mcolors.to_hex(style(label)["color"])}, (label, colours)


def _legends(fig: Figure) -> list:
    out = list(fig.legends)
    for ax in fig.axes:
        if ax.get_legend() is not None:
            out.append(ax.get_legend())
    return out


def _covered_points(fig: Figure) -> list[tuple[str, str]]:
    """(legend's first label, line label) for every 2-D line a legend box covers (its markers,
    and its segments sampled at 20 points each)."""
    fig.canvas.draw()
    hits = []
    for legend in _legends(fig):
        box = legend.get_window_extent()
        first = legend.get_texts()[0].get_text() if legend.get_texts() else ""
        for ax in fig.axes:
            if ax.name == "3d":
                continue
            for line in ax.lines:
                xy = np.asarray(line.get_xydata(), float)
                xy = xy[np.isfinite(xy).all(axis=1)]
                if not len(xy) or line.get_label().startswith("_"):
                    continue
                pts = ax.transData.transform(xy)
                if line.get_linestyle() not in ("None", "", " ") and len(pts) > 1:
                    s = np.linspace(0, 1, 20)[:, None, None]      # points along each segment
                    pts = (pts[:-1] + s * (pts[1:] - pts[:-1])).reshape(-1, 2)
                inside = ((pts[:, 0] > box.x0) & (pts[:, 0] < box.x1)
                          & (pts[:, 1] > box.y0) & (pts[:, 1] < box.y1))
                if inside.any():
                    hits.append((first, line.get_label()))
    return hits


@pytest.mark.parametrize("name", ["convergence.png", "comparison_orbits.png"])
def test_the_legends_cover_no_curve(rendered, name):
    fig = rendered[name]
    assert _covered_points(fig) == []
    boxes = [legend.get_window_extent() for legend in _legends(fig)]
    assert boxes and all(b.width > 10 and b.height > 10 for b in boxes)   # the check looked


def test_the_legend_check_can_fail():
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure()
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], label="diagonal")
    ax.legend(loc="center")
    assert _covered_points(fig) == [("diagonal", "diagonal")]
