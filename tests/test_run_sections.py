"""``python -m study run --only / --skip``: the sections chosen run, the others write nothing,
and a bad name is an error (exit status 2) before any file is written."""

from __future__ import annotations

import pytest

from study.__main__ import main
from study.run import STAGES, chosen_stages
from study.config import ConfigError

QUICK = """
[comparison]
methods = ["newton-const", "lm"]

[comparison.sweeps.newton-const]
h = [0.5]
"""


def test_only_and_skip_choose_from_the_sections():
    assert chosen_stages(None, None) == list(STAGES)
    assert chosen_stages("comparison, arms", None) == ["comparison", "arms"]
    assert chosen_stages(None, "suites,robustness") == ["calibration", "comparison", "arms"]
    assert chosen_stages("comparison,arms", "arms") == ["comparison"]


@pytest.mark.parametrize("flag", ["--only", "--skip"])
@pytest.mark.parametrize("value", ["nope", "comparison,suite", ""])
def test_a_bad_section_name_is_exit_2_and_writes_nothing(tmp_path, capsys, flag, value):
    out = tmp_path / "out"
    assert main(["run", flag, value, "--out", str(out), "--serial"]) == 2
    err = capsys.readouterr().err
    assert flag in err and "calibration, comparison, suites, robustness, arms" in err
    assert not out.exists()
    with pytest.raises(ConfigError, match=flag):
        chosen_stages(value if flag == "--only" else None, value if flag == "--skip" else None)


def test_only_comparison_runs_the_paper_and_the_comparison_alone(tmp_path, capsys):
    cfg = tmp_path / "quick.toml"
    cfg.write_text(QUICK)
    out = tmp_path / "out"
    assert main(["run", "--config", str(cfg), "--only", "comparison", "--out", str(out),
                 "--serial", "--quiet"]) == 0
    files = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert {"table1.csv", "fig4.png", "comparison.csv", "index.md"} <= files
    assert not any(f.startswith(("suite/", "robustness/", "arms/", "calibration")) for f in files)
    index = (out / "index.md").read_text()
    assert "## Every method on" in index
    for absent in ("## Results over scenario suites", "## Robustness", "## Real arms",
                   "## Calibration"):
        assert absent not in index
    listed = set((out / "MANIFEST.txt").read_text().split())
    assert files - {"MANIFEST.txt"} <= listed | {"MANIFEST.txt"}


def test_skip_comparison_leaves_its_files_and_section_out(tmp_path):
    cfg = tmp_path / "quick.toml"
    cfg.write_text(QUICK)
    out = tmp_path / "out"
    assert main(["run", "--config", str(cfg), "--skip", "calibration,comparison,suites,robustness,arms",
                 "--out", str(out), "--serial", "--quiet"]) == 0
    assert (out / "table2.csv").is_file() and not (out / "comparison.csv").exists()
    assert "## Every method on" not in (out / "index.md").read_text()
