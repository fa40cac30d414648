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
    try:
        import spatialmath  # noqa: F401
    except ImportError:   # the /sm row then says it cannot run instead (peers extra)
        forms.remove("sm")
    spec = "kernel-lm:w=0.1"
    df = bench(["panda"], [spec] + [f"{spec}/{f}" for f in forms], pose_arms=["panda"], targets=4,
               repeats=1, restarts=3, max_iter=30)
    pos, pose = df[df.task == "position"], df[df.task == "pose"]
    assert set(pos.row) - {REFERENCE} == {spec, f"{spec}/list", f"{spec}/tuple"}
    assert set(pose.row) - {REFERENCE} == {spec} | {f"{spec}/{f}" for f in forms}
    for part in (pos, pose):
        ours = part[part.row != REFERENCE]
        assert (ours.success_rate == ours[ours.row == spec].success_rate.iloc[0]).all()


@pytest.mark.parametrize("arm_name", ["panda", "ur5"])
def test_outstretched_targets_are_near_the_reach(arm_name):
    """Each outstretched target is >= 0.9 of the reach from the first joint: checked against an
    independent lower bound of the attained reach (the farthest of 3000 random configurations)
    and the arm's bound ``Arm.reach``; the random set mostly is not (the check can fail)."""
    import models
    from study.bench import OUTSTRETCHED, attained_reach, set_configurations

    arm = models.load_arm(arm_name)
    rng = np.random.default_rng(11)
    sampled = max(np.linalg.norm(arm.placement(arm.random_configuration(rng)).translation
                                 - arm.reach_center) for _ in range(3000))
    reach = attained_reach(arm, seed=0)
    assert sampled <= reach * (1 + 1e-9) and reach <= arm.reach * (1 + 1e-9)

    def ratios(target_set):
        qs = set_configurations(arm, target_set, 0, 12)
        assert all(arm.within_limits(q) for q in qs)
        return np.array([np.linalg.norm(arm.placement(q).translation - arm.reach_center) / sampled
                         for q in qs])

    assert (ratios("outstretched") >= OUTSTRETCHED).all()
    assert (ratios("random") < OUTSTRETCHED).mean() > 0.5


def test_at_limit_targets_have_joints_at_a_bound():
    import models
    from study.bench import set_configurations

    for arm_name in ("panda", "kinova"):
        arm = models.load_arm(arm_name)
        qs = set_configurations(arm, "at-limit", 0, 20)
        at = np.array([(q == arm.lower) | (q == arm.upper) for q in qs])
        assert all(arm.within_limits(q, tol=0.0) for q in qs)
        assert set(at.sum(axis=1)) <= {1, 2} and at.sum(axis=1).min() >= 1
        assert (at.sum(axis=1) == 2).any() and at[:, :].any(axis=0).sum() > 1   # drawn, not fixed
        assert not np.array([(q == arm.lower) | (q == arm.upper)
                             for q in set_configurations(arm, "random", 0, 20)]).any()


@pytest.mark.skipif(not methods.kernel.AVAILABLE, reason=methods.kernel.UNAVAILABLE)
def test_sets_rows_and_tight_tolerance():
    """Each set gives its block of rows; tight judges at 1e-6 m (ours and ik_LM's), the others
    at the given tol; the random set's targets are the plain bench's."""
    from study.bench import TIGHT_TOL

    spec = "kernel-lm:w=0.1:clamp=true"
    kw = dict(targets=2, repeats=1, restarts=1, max_iter=20)
    df = bench(["ur5"], [spec], sets="random,outstretched,at-limit,tight", **kw)
    assert list(dict.fromkeys(df.set)) == ["random", "outstretched", "at-limit", "tight"]
    assert (df[df.set == "tight"].tol == TIGHT_TOL).all() and (df[df.set != "tight"].tol == 1e-4).all()
    plain = bench(["ur5"], [spec], **kw)
    assert (plain.set == "random").all()
    assert plain.success_rate.tolist() == df[df.set == "random"].success_rate.tolist()


def test_unknown_set_is_a_named_error_and_exit_status_2(capsys):
    from study.__main__ import main
    from study.bench import UnknownTargetSet, parse_sets

    assert parse_sets("tight, random,tight") == ["tight", "random"]
    with pytest.raises(UnknownTargetSet, match="'outstreched'"):
        parse_sets("random,outstreched")
    with pytest.raises(UnknownTargetSet, match="no target set"):
        parse_sets(",")
    with pytest.raises(UnknownTargetSet):
        bench(["panda"], ["kernel-newton"], sets=["at_limit"], targets=1, repeats=1)
    assert main(["bench", "--sets", "random,bogus", "--arms", "panda", "--targets", "1"]) == 2
    captured = capsys.readouterr()
    assert "unknown target set 'bogus'" in captured.err and captured.out == ""


def test_startup_rows_time_whole_child_processes(monkeypatch):
    """--startup: the parent's clock is around the whole child, so it is at least the child's
    own split (import + first solve); the children run with the bytecode cache on."""
    from study.bench import startup

    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    assert "PYTHONDONTWRITEBYTECODE" not in startup.child_environment()
    df = startup.bench_startup("panda", runs=2)
    row = df.iloc[0]
    assert bool(row["converged"])
    assert row["min_s"] <= row["median_s"] <= row["max_s"]
    assert row["min_s"] >= row["import_methods_s"] + row["first_solve_s"] - 0.05
    assert row["import_methods_s"] > 0 and row["first_solve_s"] > 0
