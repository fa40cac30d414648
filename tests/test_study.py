"""The study: a run into a temporary folder writes every file; config errors are named."""

from __future__ import annotations

import shutil

import pandas as pd
import pytest

import methods
from study.__main__ import main
from study.config import ConfigError, load_config
from study.run import run_study

from .conftest import SMALL_STAGES

SMALL = """
[calibration]
stop_tols = [0.04]
probes = [1e-6, -0.3]
h_increments = [0.00095]
orbit_tol_start = 0.0104
orbit_tol_stop = 0.0112
orbit_tol_step = 0.0004
perturbations = [0.0, 0.05]

[comparison]
methods = ["newton-const", "newton-adaptive"]

[comparison.sweeps.newton-const]
h = [0.05, 0.5]

[comparison.sweeps.newton-adaptive]
orbit_tol = [0.0108]

[arms]
names = ["panda"]
targets = 2
methods = ["newton-const:h=1", "pink", "rtb-lm"]
""" + SMALL_STAGES

EXPECTED = [
    "index.md", "table1.csv", "table1.md", "table2.csv", "table2.md", "table3.csv", "table3.md",
    "fig4.png", "fig5.png", "fig6.png", "fig7.png", "convergence.png", "calibration.png",
    "calibration_stop_rule.csv", "calibration_probe.csv", "calibration_grid.csv",
    "calibration_sensitivity.csv", "calibration_readings.csv", "comparison.csv",
    "comparison.md", "comparison_orbits.png", "suite/summary.csv", "suite/summary.md", "suite/runs.csv",
    "suite/pareto.png", "MANIFEST.txt",
    "arms/panda/summary.md", "arms/panda/sweep.csv", "arms/panda/success_vs_budget.png",
    "robustness/summary.csv", "robustness/summary.md", "robustness/accuracy_vs_observations.png",
]


@pytest.fixture(scope="module")
def small_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "small.toml"
    path.write_text(SMALL)
    return path


@pytest.fixture(scope="module")
def small_run(tmp_path_factory, small_config):
    out = tmp_path_factory.mktemp("reports")
    assert main(["run", "--config", str(small_config), "--out", str(out)]) == 0
    return out


def test_run_writes_every_file(small_run):
    missing = [f for f in EXPECTED if not (small_run / f).is_file()]
    assert not missing
    for f in EXPECTED:
        if f.endswith(".md"):
            assert (small_run / f).read_text().strip()


def test_tables_have_the_columns_and_the_paper_numbers(small_run):
    t1 = pd.read_csv(small_run / "table1.csv")
    assert list(t1.system) == ["known", "unknown"]
    for col in ("joint_updates", "jacobian_updates", "paper_joint_updates",
                "paper_jacobian_updates", "joint_rel_diff", "jacobian_rel_diff"):
        assert col in t1.columns
    assert list(t1.paper_joint_updates) == [823, 815]
    known = t1.iloc[0]
    assert (known.joint_updates, known.jacobian_updates) == (823, 823)
    t2 = pd.read_csv(small_run / "table2.csv")
    assert list(t2.paper_jacobian_updates) == [227, 233]
    comp = pd.read_csv(small_run / "comparison.csv")
    for col in ("method", "system", "status", "joint_updates", "jacobian_updates",
                "observations", "final_error", "max_path_deviation", "wall_time_s"):
        assert col in comp.columns
    assert set(comp.method) == {"newton-const", "newton-adaptive"}
    index = (small_run / "index.md").read_text()
    assert "Interpretation used" in index and "fig7.png" in index


def test_rerun_gives_identical_numbers(tmp_path, small_config, small_run):
    cfg = load_config(small_config)
    # the sections whose tables are compared (the suites, robustness and arms have their own)
    run_study(cfg, tmp_path, log=lambda *_: None, stages=["calibration", "comparison"])
    for name in ("table1.csv", "table2.csv", "table3.csv", "calibration_grid.csv"):
        assert (tmp_path / name).read_text() == (small_run / name).read_text()
    a = pd.read_csv(tmp_path / "comparison.csv").drop(columns="wall_time_s")
    b = pd.read_csv(small_run / "comparison.csv").drop(columns="wall_time_s")
    pd.testing.assert_frame_equal(a, b)


def test_figures_end_at_the_target(small_run):
    t3 = pd.read_csv(small_run / "table3.csv")
    assert list(t3.figure) == ["fig4.png", "fig5.png", "fig6.png", "fig7.png"]
    assert (t3.final_error_m < 0.04).all()
    assert (t3.max_deviation_path_m >= t3.max_deviation_iterates_m - 1e-12).all()


def test_unknown_config_key_lists_valid_keys(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[scenario]\ntarget_point = [1, 2, 3]\n")
    with pytest.raises(ConfigError, match="target_point.*valid keys here are: .*target"):
        load_config(path)


def test_unknown_method_in_config_lists_methods(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[comparison]\nmethods = ["nope"]\n')
    with pytest.raises(methods.UnknownMethod, match="newton-const"):
        load_config(path)


def test_unknown_method_parameter_in_config_lists_valid(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[paper.constant]\nmethod = "newton-const"\nstep = 0.1\n')
    with pytest.raises(methods.UnknownParameter, match="valid parameters are: h"):
        load_config(path)


def test_malformed_config_is_named(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[scenario\n")
    with pytest.raises(ConfigError, match="broken.toml"):
        load_config(path)


def test_cli_reports_bad_method_with_exit_code_2(tmp_path, capsys):
    assert main(["run", "--methods", "nope", "--out", str(tmp_path), "--no-calibration"]) == 2
    assert "unknown method 'nope'" in capsys.readouterr().err


def test_a_sweep_table_replaces_the_default_and_is_checked(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text("[comparison.sweeps.newton-adaptive]\nh_min = [0.001, 0.002]\n")
    cfg = load_config(path)
    assert cfg["comparison"]["sweeps"]["newton-adaptive"] == {"h_min": [0.001, 0.002]}
    path.write_text("[comparison.sweeps.newton-adaptive]\nh_mini = [0.001]\n")
    with pytest.raises(methods.UnknownParameter, match="valid parameters are: h_min"):
        load_config(path)


def test_index_quotes_the_tables(small_run):
    index = (small_run / "index.md").read_text()
    for name in ("table1.csv", "table2.csv"):
        for r in pd.read_csv(small_run / name).itertuples():
            assert f"{r.joint_updates} / {r.jacobian_updates}" in index


def test_a_rerun_removes_what_it_no_longer_writes(tmp_path, small_config, small_run):
    cfg = load_config(small_config)
    shutil.copytree(small_run, tmp_path, dirs_exist_ok=True)   # a run with every section
    assert (tmp_path / "calibration_grid.csv").is_file()
    (tmp_path / "notes.txt").write_text("mine")          # not the study's: must survive
    run_study(cfg, tmp_path, log=lambda *_: None, stages=[])
    assert not (tmp_path / "calibration_grid.csv").exists()
    assert "calibration_grid" not in (tmp_path / "index.md").read_text()
    assert (tmp_path / "notes.txt").read_text() == "mine"
    listed = (tmp_path / "MANIFEST.txt").read_text().split()
    assert "index.md" in listed and "table1.csv" in listed
