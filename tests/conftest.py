"""Shared fixtures: the paper's arm and its Section-4 scenario."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import methods  # noqa: E402
import models  # noqa: E402

PAPER_Q0 = np.radians([30.0, 45.0, 30.0, 15.0])
PAPER_TARGET = np.array([2.0, 2.0, 2.0])


@pytest.fixture(scope="session")
def paper_arm() -> models.Arm:
    return models.load_arm("paper")


@pytest.fixture
def paper_problem() -> methods.Problem:
    """Section 4: Theta0 = [30, 45, 30, 15] deg, r_d = [2, 2, 2], calibrated stop rule."""
    return methods.Problem(PAPER_Q0, PAPER_TARGET, tol=0.04, norm="2", stop_test="after_step")
