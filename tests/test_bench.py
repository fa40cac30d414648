"""study bench: rows per (arm, task), raw ik_LM as the reference, the study's success check."""

from __future__ import annotations

import numpy as np
import pytest

import methods
from study.bench import REFERENCE, bench, format_table, machine

HAS_RTB = "rtb-lm" in methods.available()


def test_bench_rows_ratio_and_table():
    specs = ["newton-const:h=1", "kernel-newton"] if methods.kernel.AVAILABLE else ["newton-const:h=1"]
    if methods.kernel.AVAILABLE:
        specs.append("kernel-newton/bare")
    df = bench(["panda"], specs, pose_arms=["panda"], targets=3, repeats=2, restarts=2, max_iter=30)
    rows = ([REFERENCE] if HAS_RTB else []) + specs
    assert list(df[df.task == "position"].row) == rows and list(df[df.task == "pose"].row) == rows
    assert (df.targets == 3).all() and df.success_rate.between(0, 1).all()
    assert (df.median_ms > 0).all() and (df.p95_ms >= df.median_ms).all()
    if HAS_RTB:
        assert (df.ratio_min <= df.ratio).all() and (df.ratio <= df.ratio_max).all()
        assert np.allclose(df[df.row == REFERENCE].ratio, 1.0)
    else:
        assert df.ratio.isna().all()
    text = format_table(df)
    assert "newton-const:h=1" in text and "x ik_LM" in text
    assert "cores" in machine()


@pytest.mark.skipif(not HAS_RTB, reason="roboticstoolbox not installed")
@pytest.mark.parametrize("pose", [False, True])
def test_ik_lm_tolerance_is_matched_to_ours(pose):
    """Every ik_LM success passes the study's own check (E < tol^2/2 implies both tolerances)."""
    import models
    from study.bench import Case, _ik_lm
    from study.sweep import SweepConfig, judge

    arm = models.load_arm("ur5")
    cfg = SweepConfig(arm="ur5", task="pose" if pose else "position")
    call, _ = _ik_lm(arm, restarts=5, max_iter=30, tol=cfg.tol, rot_tol=cfg.rot_tol, pose=pose)
    rng = np.random.default_rng(8)
    wins = 0
    for i in range(20):
        T = arm.placement(arm.random_configuration(rng))
        Tep = T.homogeneous if pose else np.block([[np.eye(3), T.translation[:, None]], [0, 0, 0, 1]])
        sol = call(Case(T.translation, T.rotation if pose else None, arm.random_configuration(rng), Tep, i))
        if sol.success:
            wins += 1
            assert judge(arm, call.to_user(sol), T.translation, T.rotation if pose else None, cfg).success
    assert wins >= 15


def test_bare_row_needs_a_kernel_method():
    if not methods.kernel.AVAILABLE:
        pytest.skip(methods.kernel.UNAVAILABLE)
    with pytest.raises(methods.InvalidProblem, match="not a kernel method"):
        bench(["panda"], ["lm/bare"], targets=1, repeats=1)


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
def test_input_form_rows():
    """The form rows run the same solve as their plain row: each form where its task takes it,
    the same success on the same targets."""
    forms = ["list", "tuple", "matrix", "se3", "sm"]
    spec = "kernel-lm:w=0.1"
    df = bench(["panda"], [spec] + [f"{spec}/{f}" for f in forms], pose_arms=["panda"], targets=4,
               repeats=1, restarts=3, max_iter=30)
    pos, pose = df[df.task == "position"], df[df.task == "pose"]
    assert set(pos.row) - {REFERENCE} == {spec, f"{spec}/list", f"{spec}/tuple"}
    assert set(pose.row) - {REFERENCE} == {spec} | {f"{spec}/{f}" for f in forms}
    for part in (pos, pose):
        ours = part[part.row != REFERENCE]
        assert (ours.success_rate == ours[ours.row == spec].success_rate.iloc[0]).all()
