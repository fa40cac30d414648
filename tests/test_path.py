"""Path measures against closed forms: a path that runs past the end of its segment."""

from __future__ import annotations

import numpy as np
import pytest

from methods.errors import InvalidParameter
from methods.path import (arm_batch_fk, line_distances, path_deviation, path_metrics,
                          progress_beyond, segment_distances)


def circle(Q: np.ndarray) -> np.ndarray:
    """A one-joint 'arm' whose end point runs on the unit circle: g(phi) = (cos phi, sin phi, 0)."""
    phi = np.atleast_2d(Q)[:, 0]
    return np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)


def test_a_path_past_the_end_of_its_segment():
    # start a = g(0) = (1, 0, 0), target b = g(pi/2) = (0, 1, 0); the arm keeps turning to
    # phi = 3 pi / 4, past the target.  Closed forms (module docstring of methods.path):
    # segment deviation = |g(3pi/4) - b| = sqrt(2 - sqrt 2); line deviation = distance of
    # g(3pi/4) from the line x + y = 1 = 1 / sqrt 2; overshoot = u.(g(3pi/4) - a) - sqrt 2
    # = 1 - 1 / sqrt 2; length ratio = (3 pi / 4) / sqrt 2.
    a, b = np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    trace = np.array([[0.0], [np.pi / 4], [3 * np.pi / 4]])
    m = path_metrics(circle, trace, a, b, samples=2001)
    assert m.segment_deviation == pytest.approx(np.sqrt(2 - np.sqrt(2)), rel=1e-9)
    assert m.line_deviation == pytest.approx(1 / np.sqrt(2), rel=1e-9)
    assert m.overshoot == pytest.approx(1 - 1 / np.sqrt(2), rel=1e-9)
    assert m.length_ratio == pytest.approx(3 * np.pi / 4 / np.sqrt(2), rel=1e-6)
    # at the iterates: the last one is the farthest, as along the path
    assert m.segment_at_iterates == pytest.approx(np.sqrt(2 - np.sqrt(2)), rel=1e-12)
    # a path that stops at the target has no overshoot; the arc bulges 1 - 1/sqrt 2 off
    # the chord at phi = pi / 4, from the line and the segment alike
    m2 = path_metrics(circle, np.array([[0.0], [np.pi / 2]]), a, b, samples=2001)
    assert m2.overshoot == pytest.approx(0.0, abs=1e-12)
    assert m2.segment_deviation == pytest.approx(1 - 1 / np.sqrt(2), rel=1e-6)
    assert m2.line_deviation == pytest.approx(m2.segment_deviation, rel=1e-12)


def test_point_distances_closed_form():
    a, b = np.zeros(3), np.array([2.0, 0, 0])
    pts = np.array([[1.0, 3, 0], [-4.0, 3, 0], [5.0, 0, 4], [2.0, 0, 0]])
    assert np.allclose(segment_distances(pts, a, b), [3, 5, 5, 0])
    assert np.allclose(line_distances(pts, a, b), [3, 3, 4, 0])
    assert np.allclose(progress_beyond(pts, a, b), [-1, -6, 3, 0])
    # one point: the scalar path agrees with the vectorised one
    for p in pts:
        assert line_distances(p, a, b)[0] == pytest.approx(line_distances(p[None], a, b)[0], abs=1e-15)
    # a degenerate segment (a = b): distance from a, no progress
    assert np.allclose(segment_distances(pts, a, a), np.linalg.norm(pts, axis=1))
    assert np.allclose(line_distances(pts, a, a), np.linalg.norm(pts, axis=1))


def test_path_deviation_measures_and_bad_measure():
    a, b = np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    trace = np.array([[0.0], [3 * np.pi / 4]])
    fk = lambda q: circle(q)[0]   # noqa: E731
    seg = path_deviation(fk, trace, a, b, samples=101)[0]
    line = path_deviation(fk, trace, a, b, samples=101, measure="line")[0]
    assert seg == pytest.approx(np.sqrt(2 - np.sqrt(2)), rel=1e-9)
    assert line == pytest.approx(1 / np.sqrt(2), rel=1e-9)
    with pytest.raises(InvalidParameter, match="measure"):
        path_deviation(fk, trace, a, b, measure="plane")


def test_arm_batch_fk_is_the_arms_fk(paper_arm):
    rng = np.random.default_rng(3)
    Q = np.array([paper_arm.random_configuration(rng) for _ in range(5)])
    P = arm_batch_fk(paper_arm)(Q)
    assert P.shape == (5, 3)
    assert np.array_equal(P, np.array([paper_arm.fk(q) for q in Q]))
