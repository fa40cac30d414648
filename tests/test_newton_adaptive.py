"""newton-adaptive: STEP 1-4 behaviour read off the trace, Table 2, parameter checks."""

from __future__ import annotations

import numpy as np
import pytest

import methods
from methods.path import line_distances


def run(arm, problem, kind="known", **params):
    return methods.get("newton-adaptive", **params).solve(problem, methods.make_system(arm, kind))


def test_jacobian_renewed_exactly_when_the_orbit_leaves_the_line(paper_arm, paper_problem):
    m = methods.get("newton-adaptive")
    res = m.solve(paper_problem, methods.make_system(paper_arm))
    r0, target = res.trace_r[0], paper_problem.target
    d = line_distances(res.trace_r, r0, target)
    inner = slice(1, len(d) - 1)          # the last step ends the run before any test
    assert np.all((d[inner] > m.orbit_tol) == res.trace_renewed[inner])
    assert res.trace_renewed[0]           # STEP 1


def test_h_grows_while_kept_and_returns_to_h_min_on_renewal(paper_arm, paper_problem):
    m = methods.get("newton-adaptive", h_increment=0.0007, h_reset="h_min", orbit_tol=0.018)
    res = m.solve(paper_problem, methods.make_system(paper_arm))
    h, renewed = res.trace_h, res.trace_renewed
    assert h[1] == m.h_min
    for k in range(1, len(h) - 1):
        expected = m.h_min if renewed[k] else min(h[k] + 0.0007, m.h_max)
        assert np.isclose(h[k + 1], expected)


def test_table2_within_two_percent(paper_arm, paper_problem):
    known = run(paper_arm, paper_problem)
    unknown = run(paper_arm, paper_problem, "unknown")
    for res, (nq, nj) in ((known, (479, 227)), (unknown, (482, 233))):
        assert abs(res.counts.joint_updates - nq) <= 0.02 * nq
        assert abs(res.counts.jacobian_updates - nj) <= 0.02 * nj


def test_fewer_updates_than_constant_h(paper_arm, paper_problem):
    const = methods.get("newton-const").solve(paper_problem, methods.make_system(paper_arm))
    adaptive = run(paper_arm, paper_problem)
    assert adaptive.counts.joint_updates < const.counts.joint_updates
    assert adaptive.counts.jacobian_updates < adaptive.counts.joint_updates / 1.5


def test_huge_orbit_tolerance_keeps_the_first_jacobian(paper_arm, paper_problem):
    res = run(paper_arm, paper_problem, orbit_tol=100.0, h_max=0.05)
    assert res.counts.jacobian_updates == 1
    assert res.converged


@pytest.mark.parametrize("test", ["line", "local", "predicted"])
@pytest.mark.parametrize("reset", ["h_min", "previous", "half"])
def test_every_reading_converges(paper_arm, paper_problem, test, reset):
    res = run(paper_arm, paper_problem, orbit_test=test, h_reset=reset, orbit_tol=0.01)
    assert res.converged and res.counts.jacobian_updates <= res.counts.joint_updates


@pytest.mark.parametrize("params,match", [
    ({"orbit_test": "curve"}, "orbit_test"), ({"h_reset": "zero"}, "h_reset"),
    ({"h_factor": 0.9}, "h_factor"), ({"h_min": 0.0}, "h_min"), ({"orbit_tol": -1}, "orbit_tol"),
])
def test_bad_parameters_are_named(params, match):
    with pytest.raises(methods.InvalidParameter, match=match):
        methods.get("newton-adaptive", **params)


def test_reject_keeps_every_iterate_inside_the_band(paper_arm, paper_problem):
    m = methods.get("newton-adaptive", on_leave="reject", orbit_tol=0.01)
    res = m.solve(paper_problem, methods.make_system(paper_arm))
    assert res.converged
    r0, target = res.trace_r[0], paper_problem.target
    d = line_distances(res.trace_r, r0, target)
    kept_after_renewal = res.trace_renewed[:-1]     # a step right after a renewal is always kept
    assert np.all(d[1:][~kept_after_renewal] <= m.orbit_tol)
    # rejected trials cost observations but no joint update
    assert res.counts.observations > res.counts.joint_updates + 1
