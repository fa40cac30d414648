"""The sweep's call forms: a ``/solve`` row calls ``methods.solve``, the ``/many`` rows of a
chunk call ``methods.solve_many`` together; both must give the rows the registered method's
own form gives on the known model, and be refused where they cannot run."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from study.sweep import SweepError, run_sweep

KERNEL = "kernel-lm:w=0.1:clamp=true"


def _rows(df: pd.DataFrame, label: str) -> pd.DataFrame:
    return (df[df.method == label].drop(columns=["method", "wall_time_s"])
            .sort_values("target").reset_index(drop=True))


@pytest.mark.parametrize("task", ["position", "pose"])
def test_many_rows_equal_solve_rows_and_the_method_rows(tmp_path, task):
    # restarts=2 and max_iter=8: several targets need a second or third attempt, so the
    # batched restart policy (one solve_many call per attempt over the rows still failing)
    # is exercised, not just the first call
    labels = [KERNEL, KERNEL + "/solve", KERNEL + "/many"]
    df = run_sweep(arm="panda", task=task, targets=24, seed=3, restarts=2, max_iter=8, jobs=1,
                   methods=labels, out=tmp_path, figures=False, chunk_size=24)
    method, one, many = (_rows(df, label) for label in labels)
    assert (many.attempts > 1).any(), "the case must need restarts"
    pd.testing.assert_frame_equal(many, one)
    # the registered method's own row (its solve(problem, system) on the study's system)
    # reaches the same verdicts from the same starts
    assert list(method.success) == list(many.success)
    assert np.array_equal(method.attempts.to_numpy(), many.attempts.to_numpy())
    # a /many row's time is its share of the calls it took part in: positive, finite
    assert (df[df.method == labels[2]].wall_time_s > 0).all()


def test_many_rows_do_not_depend_on_the_chunking(tmp_path):
    a = run_sweep(arm="ur5", targets=10, seed=5, restarts=1, max_iter=10, jobs=1,
                  methods=[KERNEL + "/many"], out=tmp_path / "a", figures=False, chunk_size=10)
    b = run_sweep(arm="ur5", targets=10, seed=5, restarts=1, max_iter=10, jobs=1,
                  methods=[KERNEL + "/many"], out=tmp_path / "b", figures=False, chunk_size=3)
    pd.testing.assert_frame_equal(a.drop(columns="wall_time_s"), b.drop(columns="wall_time_s"))


def test_many_of_a_python_method_is_named(tmp_path):
    with pytest.raises(SweepError, match=r"'lm/many'.*compiled kernel methods.*'lm/solve'"):
        run_sweep(arm="panda", targets=2, methods=["lm/many"], out=tmp_path / "s", jobs=1)
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("label, message", [
    (KERNEL + "/many", r"runs on system\(s\) \['known'\], not 'unknown'"),
    # lm runs on the unknown system, but lm/solve would solve on the known model
    ("lm/solve", r"'lm/solve' calls methods.solve.*known model, not the 'unknown' system; give 'lm'"),
])
def test_call_forms_off_the_known_system_are_named(tmp_path, label, message):
    with pytest.raises(SweepError, match=message):
        run_sweep(arm="panda", targets=2, methods=[label], system="unknown", out=tmp_path / "s",
                  jobs=1)
    assert not (tmp_path / "s").exists()
