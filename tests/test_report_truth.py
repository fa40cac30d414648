"""index.md is true to the run that made it: it names the config used (hash, written copy,
differences from the default), compares with the paper only on the paper's scenario, and
names no section that was not run."""

from __future__ import annotations

import argparse
import re
import sys
import tomllib
from pathlib import Path

import pandas as pd
import pytest

import methods
from study.__main__ import build_parser, main
from study.paper.calibration import probe_table
from study.config import load_config
from study.paper import PAPER_TABLE1, PAPER_TABLE2
from study.provenance import config_diff, config_hash, toml_dumps
from study.scenario import Scenario
from .conftest import SMALL_STAGES

CUSTOM = """
[scenario]
target = [2.5, 1.5, 2.0]

[comparison]
methods = ["newton-const", "lm"]
systems = ["known"]

[comparison.sweeps.newton-const]
h = [0.5]
""" + SMALL_STAGES

PAPER_SMALL = """
[comparison]
methods = ["newton-const", "newton-adaptive"]
systems = ["known"]

[comparison.sweeps.newton-const]
h = [0.5]
""" + SMALL_STAGES


def _run(tmp_path: Path, text: str, *flags: str, quiet: bool = True) -> tuple[Path, Path]:
    cfg = tmp_path / "my.toml"
    cfg.write_text(text)
    out = tmp_path / "out"
    argv = ["run", "--config", str(cfg), "--out", str(out), *flags] + (["--quiet"] if quiet else [])
    assert main(argv) == 0
    return cfg, out


def _links(index: str) -> list[str]:
    return re.findall(r"\]\(([^)#]+)\)", index)


def test_custom_config_no_calibration_states_the_config_and_no_unrun_section(tmp_path):
    cfg_path, out = _run(tmp_path, CUSTOM, "--no-calibration", "--no-arms")
    index = (out / "index.md").read_text()
    cfg = load_config(cfg_path)
    # the config used: its hash, a written copy that loads back to it, the differing keys
    assert config_hash(cfg) in index
    copy = tomllib.loads((out / "config.toml").read_text())
    assert copy == cfg and config_hash(copy) == config_hash(cfg)
    assert "`scenario.target`" in index and "[2.5, 1.5, 2.0]" in index
    assert "my.toml" in index and "embedded default config (" not in index
    # not the paper's scenario: no comparison with its numbers
    assert "nothing below is compared with the paper" in index
    assert "the paper reproduced" not in index
    for t in (PAPER_TABLE1, PAPER_TABLE2):
        for pj, pJ in t.values():
            assert f"paper {pj} / {pJ}" not in index
    assert "paper_joint_updates" not in (out / "table1.csv").read_text()
    # sections not run are not named
    assert "calibrat" not in index.lower()
    assert "## Real arms" not in index and "arms/" not in index
    # every link points at a file this run wrote
    for link in _links(index):
        assert (out / link).is_file(), link


def test_paper_scenario_without_calibration_compares_with_the_paper_only(tmp_path):
    _, out = _run(tmp_path, PAPER_SMALL, "--only", "comparison")
    index = (out / "index.md").read_text()
    assert "paper 823 / 823" in index and "this run is on its Section 4 scenario" in index
    assert "calibrat" not in index.lower()
    listed = set((out / "MANIFEST.txt").read_text().split())
    for link in _links(index):
        assert link in listed, link


def test_run_methods_accepts_name_param_value_and_reports_progress_on_stderr(tmp_path, capsys):
    _, out = _run(tmp_path, PAPER_SMALL, "--only", "comparison",
                  "--methods", "lm:w=0.1,newton-const", quiet=False)
    captured = capsys.readouterr()
    assert "[comparison]" in captured.err and "[comparison]" not in captured.out
    comp = pd.read_csv(out / "comparison.csv")
    assert set(comp.method) == {"lm", "newton-const"}
    copy = tomllib.loads((out / "config.toml").read_text())
    assert copy["comparison"]["params"]["lm"] == {"w": 0.1}
    assert copy["comparison"]["methods"] == ["lm", "newton-const"]
    assert "`comparison.params.lm.w`" in (out / "index.md").read_text()


def test_run_methods_rejects_a_bad_parameter_by_name(tmp_path, capsys):
    assert main(["run", "--methods", "lm:wrong=1", "--out", str(tmp_path), "--quiet",
                 "--no-calibration", "--no-arms"]) == 2
    assert "wrong" in capsys.readouterr().err


def test_probe_columns_say_which_table_a_probe_reproduces():
    cfg = load_config(None)
    cfg["calibration"]["probes"] = [-0.3, 1e-6]
    t = probe_table(Scenario.from_config(cfg), cfg)
    far = t[(t.scheme == "forward") & (t.probe_rad == -0.3)].iloc[0]
    # Table 1's unknown row exactly, Table 2's not at all: the probe does not give "the row"
    assert (far.constant_joint_updates, far.constant_jacobian_updates) == PAPER_TABLE1["unknown"]
    assert far.table1_unknown_exact and not far.table2_unknown_within_2pct
    assert not far.gives_paper_unknown_rows
    assert not t.gives_paper_unknown_rows.any()


def test_config_copy_round_trips_and_diff_lists_changes():
    cfg = load_config(None)
    assert tomllib.loads(toml_dumps(cfg)) == cfg
    assert config_diff(cfg, cfg) == []
    other = load_config(None)
    other["scenario"]["tol"] = 0.05
    other["comparison"]["params"]["lm"] = {"w": 0.1}
    assert config_diff(other, cfg) == [("comparison.params.lm.w", 0.1, None),
                                       ("scenario.tol", 0.05, 0.04)]
    assert config_hash(other) != config_hash(cfg)


def _help(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit):
        main(argv)
    return capsys.readouterr().out


def test_help_has_no_markup_and_run_options_show_defaults(capsys):
    for argv in (["--help"], ["run", "--help"], ["sweep", "--help"], ["bench", "--help"]):
        text = _help(argv, capsys)
        assert "``" not in text, argv
    parser, _ = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for action in sub.choices["run"]._actions:
        if action.dest != "help":
            assert action.help and "default" in action.help, action.dest


if sys.version_info < (3, 11):  # pragma: no cover
    pytest.skip("tomllib needs Python 3.11", allow_module_level=True)
assert methods  # the registry is imported for the method names
