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


#: TOML that keeps the scenario-suite and robustness stages of a test's study run small (a
#: few scenarios each): append it to a test config that has neither section.
SMALL_STAGES = """
[suite]
arms = ["paper"]
methods = ["newton-adaptive", "corridor-line"]
tuning = 2
evaluation = 3
pareto_methods = ["corridor-line"]

[suite.arm.paper]
systems = ["known", "unknown"]

[robustness]
arms = ["panda"]
targets = 1
noise_mm = [0.0, 0.5]
model_errors_mm_deg = [[1.0, 0.2]]
paper_break_noise_m = []
goal_methods = []
goal_methods_every_arm = []
"""


def small_stages(cfg: dict) -> dict:
    """The same for a config already loaded (a dict): a small suite, a one-target robustness."""
    cfg["suite"].update(arms=["paper"], methods=["newton-adaptive", "corridor-line"], tuning=2,
                        evaluation=3, pareto_methods=["corridor-line"])
    cfg["suite"]["arm"]["paper"]["systems"] = ["known", "unknown"]
    cfg["robustness"].update(arms=["panda"], targets=1, noise_mm=[0.0, 0.5],
                             model_errors_mm_deg=[[1.0, 0.2]], paper_break_noise_m=[],
                             goal_methods=[], goal_methods_every_arm=[])
    return cfg


def wait_for_pause(proc, flag, timeout: float, who: str) -> None:
    """Wait until the subprocess ``proc`` has written the file ``flag`` (it then pauses), and
    fail if it ends first or takes longer than ``timeout`` seconds."""
    import time

    deadline = time.monotonic() + timeout
    while not flag.exists():
        assert proc.poll() is None, f"the {who} ended before the pause"
        assert time.monotonic() < deadline, f"the {who} never reached the pause"
        time.sleep(0.05)
