"""study.tracking: a tiny run end to end, and render() reading only the written files."""

from __future__ import annotations

import pandas as pd
import pytest

from study.tracking import render
from study.tracking.run import Config, compute


def test_tiny_run_and_render(tmp_path):
    cfg = Config(arms=["panda"], paths=["circle"], methods=["kernel", "pinv"], pink=True, dt=2e-3,
                 speed=0.5, loop_methods=["kernel"], loop_systems=["nominal", "unknown"])
    out = tmp_path / "tracking"
    files = compute(cfg, out, progress=False)
    names = {f.name for f in files}
    assert {"tracking.csv", "tracking.md", "goals.csv", "goals.md", "paths_3d.png",
            "error_known.png", "closed_loop.png"} <= names
    df = pd.read_csv(out / "tracking.csv")
    import importlib.util
    pink = importlib.util.find_spec("pink") is not None   # the peers extra
    assert len(df) == 2 + pink + 2   # kernel, pinv (and pink); the loop on two systems
    assert (df[["viol_position", "viol_velocity", "viol_acceleration"]].to_numpy() == 0).all()
    text = render(out)
    assert text is not None and "tracking/tracking.md" in text and "tracking/paths_3d.png" in text
    goals = pd.read_csv(out / "goals.csv")
    # the verdicts are those of goals.csv: flip one and render follows
    n_fail = text.count("| FAIL |")
    assert n_fail == int((~goals["pass"].astype(bool)).sum())
    goals.loc[0, "pass"] = not bool(goals.loc[0, "pass"])
    goals.to_csv(out / "goals.csv", index=False)
    assert render(out).count("| FAIL |") != n_fail
    assert render(tmp_path / "absent") is None


def test_config_rejects_unknown_keys(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('arms = ["panda"]\nbogus = 1\n')
    with pytest.raises(ValueError, match="bogus"):
        Config.load(f)
