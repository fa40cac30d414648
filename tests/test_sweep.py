"""The random-target sweep: files, resuming, the study's own success check, unavailable peers,
bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import pandas as pd
import pytest

import methods
from methods import registry
from study import engine
from study.engine.store import Store
from study.sweep import KEY, SweepError, read_rows, run_sweep

from .conftest import wait_for_pause

ROOT = Path(__file__).resolve().parents[1]
FAST = ["newton-const:h=1.0", "newton-adaptive:h_min=0.3"]
SMALL = dict(arm="ur5", task="position", targets=3, seed=1, restarts=1, max_iter=200, jobs=1)
FILES = ["sweep.sqlite", "sweep.json", "sweep.csv", "summary.csv", "summary.md", "success_vs_budget.png",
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


def test_interrupted_sweep_resumes_to_the_uninterrupted_result(tmp_path, capsys):
    whole = run_sweep(methods=FAST, out=tmp_path / "whole", **SMALL)
    part = tmp_path / "part"
    first = run_sweep(methods=FAST, out=part, max_rows=2, **SMALL)
    assert len(first) == 2 and not (part / "summary.csv").exists()
    assert len(read_rows(part / "sweep.csv")) == 2  # the export holds what the store holds
    resumed = run_sweep(methods=FAST, out=part, progress=True, **SMALL)
    assert "resuming: 2 of 6 done" in capsys.readouterr().err
    assert resumed.attrs["engine"]["rows"] == 4  # only the missing rows were computed
    pd.testing.assert_frame_equal(_numbers(resumed), _numbers(whole), check_exact=True)
    written = read_rows(part / "sweep.csv")
    assert len(written) == 6 and not written.duplicated(["method", "target"]).any()
    # a rerun recomputes nothing (and starts no executor)
    again = run_sweep(methods=FAST, out=part, **SMALL)
    assert again.attrs["engine"] == {}
    pd.testing.assert_frame_equal(again, resumed, check_exact=True)
    assert len(pd.read_csv(part / "sweep.csv")) == 6


_KILLED_CLIENT = """
import sys, time
import study.engine.store as st
flag, at = sys.argv[1], int(sys.argv[2])
calls = [0]
encode = st._encode
def paused(row):          # encoding happens inside the store's transaction
    calls[0] += 1
    if calls[0] == at:
        open(flag, "w").close()
        time.sleep(120)
    return encode(row)
st._encode = paused
from study.__main__ import main
sys.exit(main(sys.argv[3:]))
"""


def test_client_killed_mid_transaction_resumes_to_the_same_rows(tmp_path):
    """SIGKILL of the client inside a chunk's transaction: the store keeps the chunks before,
    the rerun says so and computes the rest; the rows equal an uninterrupted run's."""
    args = ["sweep", "--arm", "ur5", "--targets", "6", "--seed", "1", "--restarts", "1",
            "--max-iter", "200", "--methods", ",".join(FAST), "--jobs", "1", "--chunk-size", "4"]
    whole = run_sweep(methods=FAST, out=tmp_path / "whole", **{**SMALL, "targets": 6})
    out, flag = tmp_path / "killed", tmp_path / "flag"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_CLIENT, str(flag), "6", *args,
                             "--out", str(out)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for_pause(proc, flag, 120, "client")
        assert (out / "sweep.sqlite-journal").exists()  # inside the 2nd chunk's transaction
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    with Store(out / "sweep.sqlite", KEY) as s:
        assert len(s) == 4 and s.integrity() == "ok"  # the first chunk, whole; nothing of the 2nd
    rerun = subprocess.run([sys.executable, "-m", "study", *args, "--out", str(out)], cwd=ROOT,
                           env=env, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stderr
    assert "resuming: 4 of 12 done" in rerun.stderr
    with Store(out / "sweep.sqlite", KEY) as s:
        assert len(s) == 12 and len(s.keys()) == 12
    pd.testing.assert_frame_equal(_numbers(read_rows(out / "sweep.csv")), _numbers(whole),
                                  check_exact=True)


def test_other_code_version_is_refused_unless_fresh(tmp_path, monkeypatch):
    run_sweep(methods=FAST[:1], out=tmp_path, **{**SMALL, "targets": 1})
    monkeypatch.setattr(engine, "_VERSION", "0.1.0+000000000000")
    with pytest.raises(SweepError, match="written by code version .* this is 0.1.0.000000000000.*--fresh"):
        run_sweep(methods=FAST[:1], out=tmp_path, **{**SMALL, "targets": 1})
    rows = run_sweep(methods=FAST[:1], out=tmp_path, fresh=True, **{**SMALL, "targets": 2})
    assert len(rows) == 2 and rows.attrs["engine"]["rows"] == 2  # computed again, all of it
    with Store(tmp_path / "sweep.sqlite", KEY) as s:
        assert s.meta()["code_version"] == "0.1.0+000000000000"
    assert json.loads((tmp_path / "sweep.json").read_text())["code_version"] == "0.1.0+000000000000"


def test_unusable_files_are_named(tmp_path):
    (tmp_path / "sweep.sqlite").write_bytes(b"garbage " * 200)
    with pytest.raises(SweepError, match=f"{tmp_path / 'sweep.sqlite'} is not a readable store"):
        run_sweep(methods=FAST[:1], out=tmp_path, **SMALL)
    old = tmp_path / "old"
    old.mkdir()
    (old / "sweep.csv").write_text("arm,task\n")
    with pytest.raises(SweepError, match="sweep.csv has no store sweep.sqlite.*--fresh"):
        run_sweep(methods=FAST[:1], out=old, **SMALL)
    assert len(run_sweep(methods=FAST[:1], out=old, fresh=True, **SMALL)) == 3


def test_malformed_sweep_csv_is_named_with_its_line(tmp_path):
    run_sweep(methods=FAST[:1], out=tmp_path, **SMALL)
    path = tmp_path / "sweep.csv"
    lines = path.read_text().splitlines()
    path.write_text("\n".join(lines[:2] + [lines[2].replace(",1,", ",x,", 1)] + lines[3:]) + "\n")
    with pytest.raises(SweepError, match=f"{path}: line 3: column 'target': 'x'"):
        read_rows(path)
    path.write_text("\n".join(lines[:3] + ["ur5,position,cut"]) + "\n")
    with pytest.raises(SweepError, match=f"{path}, line 4: 3 fields"):
        read_rows(path)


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


def test_a_negative_seed_is_named(tmp_path):
    """--seed -1 (or seed=-1 in Python) is a clear error, not numpy's traceback."""
    with pytest.raises(SweepError, match=r"seed must be an integer >= 0 \(at most 2147483647\), got -1"):
        run_sweep("panda", "position", 2, -1, ["lm"], tmp_path / "s", jobs=1)
    from study.__main__ import main
    with pytest.raises(SystemExit):
        main(["sweep", "--arm", "panda", "--seed", "-1"])
