"""The section of index.md, read only from the committed files of ``reports/reach``."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

#: recall the map must reach on the voxels hit by random configurations
RECALL_GOAL = 0.995
#: wall-time goal of the map [s] (measured by the run that wrote the folder)
TIME_GOAL_S = 60.0
#: the case the wall-time goal is stated for: (arm, voxel [m], orientations)
GOAL_CASE = ("panda", 0.05, 50)


def _value(counts: pd.DataFrame, name: str) -> int:
    row = counts.loc[counts["count"] == name, "value"]
    if row.empty:
        raise ValueError(f"reach/counts.csv has no row {name!r}")
    return int(row.iloc[0])


def render(folder: Path) -> str | None:
    """Markdown of the section (links relative to reports/), or None without the folder."""
    folder = Path(folder)
    if not (folder / "counts.csv").is_file():
        return None
    counts = pd.read_csv(folder / "counts.csv")
    settings = pd.read_csv(folder / "settings.csv", dtype=str)
    s = dict(zip(settings["setting"], settings["value"]))
    run = pd.read_csv(folder / "run.csv")
    total = run.loc[run["stage"] == "total", "wall_s"]
    executor = [t for t in run["stage"] if str(t).startswith("executor: ")]
    hit = _value(counts, "recall check: voxels hit")
    ok = _value(counts, "recall check: hit and marked reachable")
    reach = _value(counts, "position-reachable: total")
    within = _value(counts, "voxels within reach")
    verified = _value(counts, "stored q re-checked by FK (Pinocchio)")
    dropped = _value(counts, "stored q refuted by FK (dropped)")
    pairs = _value(counts, "orientation pairs (reachable voxels x K)")
    found = _value(counts, "orientation pairs found: total")
    lines = [f"## Reachability map of {s.get('arm', '?')}", ""]
    lines.append(f"{float(s['voxel']) * 100:g} cm voxels x {s['orientations']} orientations sampled "
                 f"uniformly on SO(3) (seed {s['seed']}): {reach} of the {within} voxels within "
                 f"reach are position-reachable; {found} of their {pairs} (voxel, orientation) "
                 f"pairs were found ({found / pairs:.1%})." if pairs else "No voxel was reachable.")
    lines.append("")
    if hit:
        rec = ok / hit
        verdict = "met" if rec >= RECALL_GOAL else "not met"
        lines.append(f"- Recall: of the {hit} voxels hit by the end frames of "
                     f"{_value(counts, 'recall check: configurations drawn')} random in-limit "
                     f"configurations (a seed of their own), {ok} are marked reachable "
                     f"({rec:.2%}; goal >= {RECALL_GOAL:.1%}: **{verdict}**).")
    lines.append(f"- Every reachable voxel's stored q re-checked by Pinocchio's FK: {verified} "
                 f"passed, {dropped} refuted"
                 + (" (**met**)." if dropped == 0 else " (**not met**: those voxels were dropped)."))
    if not total.empty:
        t = float(total.iloc[0])
        ex = executor[0].removeprefix("executor: ") if executor else "?"
        text = f"- Wall time of the map: {t:.1f} s ({ex})"
        if (s.get("arm"), float(s["voxel"]), int(s["orientations"])) == GOAL_CASE:
            verdict = "met" if t <= TIME_GOAL_S else "not met"
            text += (f"; goal <= {TIME_GOAL_S:g} s for panda at 5 cm x 50 orientations on the "
                     f"2-core machine: **{verdict}** in this run, under whatever load it had")
        lines.append(text + ".")
    lines += ["", "Tables: [counts](reach/counts.md), [settings](reach/settings.md), "
              "[run](reach/run.md); the grid: [reach/grid.csv](reach/grid.csv).", "",
              "![slices](reach/slices.png)", "", "![manipulability](reach/slices_manipulability.png)",
              "", "![3-D view](reach/view3d.png)", ""]
    return "\n".join(lines)
