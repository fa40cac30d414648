"""A sweep's warm-up and its summary's word on a method that fails everywhere; the suites'
standalone command reports progress with counts and an ETA."""

from __future__ import annotations

import pandas as pd

import study.sweep as sweep_mod
from study.sweep import TIMING_COLUMNS, run_sweep

SMALL = dict(arm="ur5", targets=2, seed=4, restarts=0, max_iter=30, jobs=1, figures=False)


def test_the_warm_up_changes_no_row(tmp_path, monkeypatch):
    calls = []
    real = sweep_mod.warm_up
    monkeypatch.setattr(sweep_mod, "warm_up", lambda cfg, spec: calls.append(spec.label) or real(cfg, spec))
    sweep_mod.engine.clear_cache()
    warm = run_sweep(out=tmp_path / "warm", methods=["lm", "newton-const:h=1"], **SMALL)
    assert calls == ["lm", "newton-const:h=1"]          # once per method, at set-up
    monkeypatch.setattr(sweep_mod, "warm_up", lambda cfg, spec: None)
    sweep_mod.engine.clear_cache()
    cold = run_sweep(out=tmp_path / "cold", methods=["lm", "newton-const:h=1"], **SMALL)
    cols = [c for c in warm.columns if c not in TIMING_COLUMNS]
    pd.testing.assert_frame_equal(warm[cols], cold[cols])


def test_the_summary_says_why_a_method_fails_everywhere(tmp_path):
    run_sweep(out=tmp_path, methods=["newton-const", "lm"], **SMALL)
    md = (tmp_path / "summary.md").read_text()
    assert "Why 0 %" in md
    line = next(x for x in md.splitlines() if x.startswith("- `newton-const`"))
    assert "`max_iter` on 2" in line and "1 attempt(s) of at most 30 joint updates" in line
    # the default step h = 0.005: 30 updates leave (1 - 0.005)^30 = 0.86 of the error
    assert "h = 0.005" in line and f"{0.995 ** 30:.3g}" in line
    assert not any(x.startswith("- `lm`") for x in md.splitlines())


def test_the_suites_command_reports_its_progress(tmp_path, capsys):
    from study.suites.report import main

    cfg = tmp_path / "tiny.toml"
    cfg.write_text('[suite]\narms = ["paper"]\nmethods = ["newton-adaptive", "corridor-line"]\n'
                   'tuning = 1\nevaluation = 2\npareto = false\n'
                   '[suite.arm.paper]\nsystems = ["known"]\n')
    assert main(["--config", str(cfg), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "[scenario suites] " in err and "[scenario suites] done: " in err
