"""Every section of the config is checked before any file is written: each bad value a named
error (exit status 2 at the command line) naming its key, and the output folder never made."""

from __future__ import annotations

import pytest

from study.__main__ import main
from study.config import ConfigError, load_config

CASES = [
    ("[robustness]\ntargets = 0", "robustness.targets"),
    ("[robustness]\ntol_fraction = 0", "robustness.tol_fraction"),
    ("[robustness]\naccuracy_m = 0", "robustness.accuracy_m"),
    ("[robustness]\nattempts = 0", "robustness.attempts"),
    ("[robustness]\nnoise_mm = [nan]", "robustness.noise_mm"),
    ("[robustness]\nmax_iter = 0", "robustness.max_iter"),
    ("[robustness]\narms = [\"nope\"]", "robustness.arms"),
    ("[robustness]\ngoal_arms = [\"ur5\"]", "robustness.goal_arms"),
    ("[robustness]\nmodel_errors_mm_deg = [[1.0]]", "robustness.model_errors_mm_deg"),
    ("[robustness]\nmethods = [\"nope\"]", "robustness.methods"),
    ("[suite]\narms = [\"nope\"]", "suite.arms"),
    ("[suite]\nbootstrap = 0", "suite.bootstrap"),
    ("[suite.arm.paper]\nband_m = [1.0]", "suite.arm.paper.band_m"),
    ("[suite.arm.panda]\nband_reach = [0.6, 0.1]", "suite.arm.panda.band_reach"),
    ("[suite]\nevaluation = -1", "suite.evaluation"),
    ("[suite]\nsystems = [\"k\"]", "suite.systems"),
    ("[suite.arm.paper]\nsystems = [\"k\"]", "suite.arm.paper.systems"),
    ("[suite]\ngoal_method = \"nope\"", "suite.goal_method"),
    ("[suite]\nmethods = [\"nope\"]", "suite.methods"),
    ("[suite]\ntuning_seed = 2000", "overlap"),
    ("[suite.arm.paper]\ntol = 0", "suite.arm.paper.tol"),
    ("[suite]\npareto_arm = \"nope\"", "suite.pareto_arm"),
    ("[arms]\nmethods = [\"nope\"]", "arms.methods"),
    ("[arms]\nmethods = [\"lm:w=abc\"]", "arms.methods"),
    ("[arms]\nmethods = [\"lm:nope=1\"]", "arms.methods"),
    ("[arms]\nnames = [\"nope\"]", "arms.names"),
]


@pytest.mark.parametrize("toml,key", CASES)
def test_a_bad_value_is_named_before_any_file(tmp_path, capsys, toml, key):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml + "\n")
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")) as exc:
        load_config(cfg)
    assert str(cfg) in str(exc.value)
    out = tmp_path / "out"
    assert main(["run", "--config", str(cfg), "--out", str(out), "--serial", "--quiet"]) == 2
    assert key in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("module", ["study.robustness", "study.suites.report"])
def test_the_standalone_commands_check_the_config_too(tmp_path, capsys, module):
    import importlib

    cfg = tmp_path / "bad.toml"
    cfg.write_text("[robustness]\ntargets = 0\n[suite]\nbootstrap = 0\n")
    out = tmp_path / "out"
    code = importlib.import_module(module).main(["--config", str(cfg), "--out", str(out)])
    assert code == 2
    captured = capsys.readouterr()
    assert "must be an integer" in captured.out + captured.err
    assert not out.exists()


def test_the_shipped_configs_pass():
    for name in (None, "study/suite_large.toml", "study/shifted.toml", "study/robustness_large.toml"):
        load_config(name)


def test_the_default_config_names_commands_that_exist():
    """Every ``python -m study...`` command in study/default.toml names a module with a main."""
    import importlib
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "study" / "default.toml").read_text()
    commands = re.findall(r"python -m (study[\w.]*)(?: (\w+))?", text)
    assert commands
    from study.__main__ import SUBCOMMANDS

    for module, word in commands:
        if module == "study":
            assert word in SUBCOMMANDS, word
        else:
            assert hasattr(importlib.import_module(module), "main"), module


def test_a_suite_without_the_reference_method_runs(tmp_path):
    """``[suite] methods = ["corridor-line"]`` (no newton-adaptive to compare with): the suite
    runs and its section says so, instead of failing on an empty head-to-head table."""
    from study.suites.report import write_suite

    cfg = load_config(None)
    cfg["suite"].update(arms=["paper"], methods=["corridor-line"], tuning=1, evaluation=2,
                        pareto=False, goal_method="corridor-line")
    cfg["suite"]["arm"]["paper"]["systems"] = ["known"]
    files, text, tables = write_suite(cfg, tmp_path / "suite")
    assert len(tables["suite_head_to_head"]) == 0
    assert "corridor-line" in text and "Head-to-head with `newton-adaptive` per scenario" not in text
    assert "head_to_head.md" not in text            # not written: not linked
    assert (tmp_path / "suite" / "summary.csv").is_file()
