"""The random-target sweep: files, resuming, the study's own success check, unavailable peers,
bad input."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import pandas as pd
import pytest

import methods
from methods import registry
from study.sweep import SweepError, read_rows, run_sweep

ROOT = Path(__file__).resolve().parents[1]
FAST = ["newton-const:h=1.0", "newton-adaptive:h_min=0.3"]
SMALL = dict(arm="ur5", task="position", targets=3, seed=1, restarts=1, max_iter=200, jobs=1)
FILES = ["sweep.json", "sweep.csv", "summary.csv", "summary.md", "success_vs_budget.png",
         "wall_time.png"]


def _numbers(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["wall_time_s"]).sort_values(["method", "target"]).reset_index(drop=True)


def test_sweep_writes_every_file(tmp_path):
    rows = run_sweep(methods=FAST, out=tmp_path, **SMALL)
    for name in FILES:
        assert (tmp_path / name).stat().st_size > 0, name
    assert len(rows) == 6 and set(rows["method"]) == set(FAST)
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert list(summary["method"]) == FAST
    for col in ("success_rate", "joint_updates_median", "joint_updates_p95",
                "jacobian_updates_median", "observations_p95", "wall_time_s_median",
                "limit_violations"):
        assert col in summary.columns
    assert "| newton-const:h=1.0 |" in (tmp_path / "summary.md").read_text()
    # every method got the same targets
    assert rows.groupby("target")[["target_x", "target_y", "target_z"]].nunique().max().max() == 1


def test_interrupted_sweep_resumes_to_the_uninterrupted_result(tmp_path):
    whole = run_sweep(methods=FAST, out=tmp_path / "whole", **SMALL)
    part = tmp_path / "part"
    first = run_sweep(methods=FAST, out=part, max_rows=2, **SMALL)
    assert len(first) == 2 and not (part / "summary.csv").exists()
    # an interruption in the middle of writing a row leaves a cut last line
    with (part / "sweep.csv").open("a") as fh:
        fh.write("ur5,position,newton-const:h=1.0,2,1,Tr")
    resumed = run_sweep(methods=FAST, out=part, **SMALL)
    pd.testing.assert_frame_equal(_numbers(resumed), _numbers(whole), check_exact=True)
    written = read_rows(part / "sweep.csv")
    assert len(written) == 6 and not written.duplicated(["method", "target"]).any()
    # a rerun recomputes nothing
    again = run_sweep(methods=FAST, out=part, **SMALL)
    pd.testing.assert_frame_equal(again, resumed, check_exact=True)
    assert len(pd.read_csv(part / "sweep.csv")) == 6


def test_other_arguments_in_the_same_folder_are_refused(tmp_path):
    run_sweep(methods=FAST[:1], out=tmp_path, **{**SMALL, "targets": 1})
    with pytest.raises(SweepError, match="other arguments"):
        run_sweep(methods=FAST[:1], out=tmp_path, **{**SMALL, "targets": 1, "seed": 2})


def test_parallel_cli_gives_the_same_numbers(tmp_path):
    serial = run_sweep(methods=FAST[:1], out=tmp_path / "serial", **SMALL)
    out = tmp_path / "cli"
    proc = subprocess.run(
        [sys.executable, "-m", "study", "sweep", "--arm", "ur5", "--targets", "3", "--seed", "1",
         "--restarts", "1", "--max-iter", "200", "--methods", FAST[0], "--out", str(out),
         "--jobs", "2"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert "3/3" in proc.stderr  # the progress bar
    pd.testing.assert_frame_equal(_numbers(read_rows(out / "sweep.csv")), _numbers(serial),
                                  check_exact=True)


@dataclass
class _Liar(methods.Method):
    """Claims convergence but returns its start unchanged."""

    def _solve(self, problem, system, rec):
        return methods.Status.CONVERGED, ""

    def solve(self, problem, system, task=None):
        res = super().solve(problem, system, task)
        res.status = methods.Status.CONVERGED  # past Method.solve's own check of the claim
        return res


def test_success_is_judged_by_the_study(tmp_path):
    methods.register("test-liar", description="claims success, returns q0")(_Liar)
    try:
        rows = run_sweep(methods=["test-liar", FAST[0]], out=tmp_path, **SMALL)
    finally:
        registry._REGISTRY.pop("test-liar")
    liar = rows[rows["method"] == "test-liar"]
    assert (liar["status"] == "converged").all()
    assert not liar["success"].any() and (liar["pos_error"] > 1e-4).all()
    assert liar["attempts"].eq(2).all()  # judged failed, so the restart policy tried again


@dataclass
class _FailsThenRaises(methods.Method):
    """First attempt on a target: claims convergence at its start (judged failed); any later
    attempt raises a method error.  ``always`` raises at once."""

    always = False
    seen: ClassVar[set] = set()

    def _solve(self, problem, system, rec):
        key = tuple(problem.target)
        if self.always or key in self.seen:
            raise methods.MethodError("boom")
        self.seen.add(key)
        return methods.Status.CONVERGED, ""


@dataclass
class _AlwaysRaises(_FailsThenRaises):
    always = True


def test_error_rows_are_errors_not_limit_violations(tmp_path):
    _FailsThenRaises.seen.clear()
    methods.register("test-late-error", description="fails, then raises")(_FailsThenRaises)
    methods.register("test-error", description="always raises")(_AlwaysRaises)
    try:
        rows = run_sweep(methods=["test-late-error", "test-error"], out=tmp_path, **SMALL)
    finally:
        registry._REGISTRY.pop("test-late-error")
        registry._REGISTRY.pop("test-error")
    assert (rows["status"] == "error").all() and not rows["success"].any()
    assert rows["message"].str.contains("boom").all()
    late = rows[rows["method"] == "test-late-error"]
    assert late["attempts"].eq(2).all()
    # the verdict is the erroring attempt's (none), not the first attempt's judged miss
    assert rows["pos_error"].isna().all() and rows["limit_violation"].isna().all()
    assert rows["within_limits"].isna().all()
    summary = pd.read_csv(tmp_path / "summary.csv")
    assert summary["limit_violations"].eq(0).all()
    assert summary["errors"].eq(SMALL["targets"]).all()
    # the same when read back from sweep.csv (the limit check is written empty)
    written = read_rows(tmp_path / "sweep.csv")
    assert written["within_limits"].isna().all() and (written["status"] == "error").all()


def test_missing_peer_is_reported_unavailable(tmp_path):
    saved = registry._REGISTRY.get("pink")
    methods.register_unavailable("pink", "package pink not installed; install with: pip install "
                                 "pin-pink", external=True)
    try:
        rows = run_sweep(methods=[FAST[0], "pink"], out=tmp_path, **SMALL)
    finally:
        if saved is None:
            registry._REGISTRY.pop("pink")
        else:
            registry._REGISTRY["pink"] = saved
    assert set(rows["method"]) == {FAST[0]}
    md = (tmp_path / "summary.md").read_text()
    assert "`pink`: unavailable" in md and "pip install pin-pink" in md


def test_bad_input(tmp_path):
    with pytest.raises(SweepError, match="positive"):
        run_sweep(methods=FAST, out=tmp_path, **{**SMALL, "targets": 0})
    with pytest.raises(SweepError, match="supports task"):
        run_sweep(methods=["newton-adaptive"], out=tmp_path, **{**SMALL, "task": "pose"})
    with pytest.raises(SweepError, match="registered methods"):
        run_sweep(methods=["no-such-method"], out=tmp_path, **SMALL)
    with pytest.raises(SweepError, match="valid parameters"):
        run_sweep(methods=["newton-const:step=1"], out=tmp_path, **SMALL)


@pytest.mark.parametrize("argv,message", [
    (["--arm", "ur5", "--targets", "0"], "positive integer"),
    (["--arm", "ur5", "--targets", "-3"], "positive integer"),
    (["--arm", "no-such-arm"], "panda"),
    (["--arm", "ur5", "--task", "pose", "--methods", "newton-adaptive"], "supports task"),
])
def test_cli_bad_input_exits_2(tmp_path, capsys, argv, message):
    from study.__main__ import main

    try:
        code = main(["sweep", *argv, "--out", str(tmp_path)])
    except SystemExit as exc:  # argparse errors
        code = exc.code
    assert code == 2
    assert message in capsys.readouterr().err
