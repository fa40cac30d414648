"""The command line's bad input: each case a named error on stderr with exit status 2, before
any file is written, and no traceback."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from study.__main__ import main

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(argv: list[str], capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    return int(code), capsys.readouterr().err


SWEEP = ["sweep", "--arm", "ur5", "--targets", "1", "--methods", "lm"]


@pytest.mark.parametrize("extra,message", [
    (["--scheduler", "ucx://127.0.0.1:1"], "scheme 'ucx' is not supported"),
    (["--scheduler", "127.0.0.1"], "give HOST:PORT"),
    (["--max-iter", str(2 ** 63)], "max_iter must be a positive integer"),
    (["--restarts", str(2 ** 40)], "restarts must be an integer >= 0"),
])
def test_sweep_bad_input(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    code, err = _run([*SWEEP, *extra, "--out", str(out)], capsys)
    assert code == 2 and message in err and "Traceback" not in err
    assert not out.exists()


def test_sweep_out_an_existing_file(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("mine")
    code, err = _run([*SWEEP, "--jobs", "1", "--out", str(f)], capsys)
    assert code == 2 and "is a file" in err and f.read_text() == "mine"


def test_a_scheduler_that_does_not_answer_leaves_no_traceback(tmp_path):
    """The named error, then a clean exit: no Dask client half made whose clean-up printed a
    ``Client.__del__`` traceback seconds later."""
    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "study", *SWEEP, "--scheduler",
                           f"tcp://127.0.0.1:{_free_port()}", "--connect-timeout", "2",
                           "--out", str(out)], capture_output=True, text=True, env=env,
                          timeout=120)
    assert proc.returncode == 2
    assert "cannot connect to tcp://127.0.0.1:" in proc.stderr
    assert "Traceback" not in proc.stderr and "__del__" not in proc.stderr
    assert not out.exists()


def test_lock_adds_to_the_arms_own_locks(tmp_path, capsys):
    out = tmp_path / "out"
    code, _ = _run(["sweep", "--arm", "panda", "--targets", "1", "--methods", "lm", "--jobs", "1",
                    "--restarts", "0", "--lock", "panda_joint7", "--out", str(out)], capsys)
    assert code == 0
    locked = json.loads((out / "sweep.json").read_text())["locked_joints"]
    assert locked == ["panda_finger_joint1", "panda_finger_joint2", "panda_joint7"]
    import pandas as pd

    q = pd.read_csv(out / "sweep.csv").q.iloc[0]
    assert len(q.split()) == 6          # 7 joints, one more locked


@pytest.mark.parametrize("argv,message", [
    (["bench", "--arms", "", "--pose-arms", ""], "name no arm"),
    (["bench", "--arms", "nope", "--pose-arms", ""], "'nope' is not a catalog arm"),
    (["bench", "--arms", "ur5", "--methods", ""], "names no method"),
    (["bench", "--arms", "ur5", "--csv", "{tmp}/missing/b.csv"], "does not exist"),
    (["bench", "--arms", "ur5", "--csv", "{tmp}"], "is a folder"),
    (["bench", "--arms", "ur5", "--misses", "{tmp}/missing/m.json"], "does not exist"),
    (["scaling", "--skip", "nope"], "'nope' is not a part"),
])
def test_bench_and_scaling_bad_input(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    code, err = _run(argv, capsys)
    assert code == 2 and message in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []
