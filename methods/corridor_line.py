"""``corridor-line``: the paper's controllable h as a closed-form line-following step.

The paper (Section 3.2, STEP 1-4) holds the Jacobian while the end point moves straight to
the target and renews it when the end point leaves the straight orbit.  Here each step asks
the held Jacobian for the end point's next point *on the start-target line*, a step length s
ahead, corrects the held Jacobian by a free rank-one secant update after every step, renews it
only when the observed end point misses the prediction by more than the corridor, and sizes
the next step from the last miss (the controllable h, in metres along the line).  No iterative
solver: every step is one damped least-squares solve of a 3 x 3 system (a few more when joint
limits clamp joints).  Where joint limits stop the line, a rescue goes back along the path
taken and follows the line again with a null-space pull (to mid-range, then, on the known
system, toward a configuration at the target that a search on the model found).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from . import linalg
from .base import (Method, SingularJacobian, check_own_progress, continuous_mask, joint_step,
                   own_progress, positive, spd_step, step_limits)
from .errors import InvalidParameter
from .problem import Problem
from .registry import register
from .result import IKResult, Recorder, Status
from .system import System

#: a joint this close to a limit [rad] counts as stopped there (the rescue's trigger)
LIMIT_HIT = 1e-9

#: the model search of the second rescue: the Python Levenberg-Marquardt of methods.solve's
#: default rule (no compile on a first use)
SEARCH_METHOD = "lm:w=0.1"
#: what made a step (``IKResult.step_rules``)
RULES = ("line", "goal", "line-clamped", "goal-clamped", "retrace")


def damped_step(G: np.ndarray, dr: np.ndarray, lam: float) -> np.ndarray:
    """dq = G' (G G' + lam I)^-1 dr, the damped least-squares step (lam [m^2] >= 0;
    lam = 0 is the paper's pseudo-inverse step, eq. 12-13)."""
    return spd_step(G, dr, lam)


def clamped_step(G: np.ndarray, dr: np.ndarray, lam: float, lo: np.ndarray, hi: np.ndarray,
                 z: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """The damped step to ``dr`` within the box lo <= dq <= hi, by clamping.

    Joints whose step leaves the box are fixed at the bound they cross and the others solve
    for what remains, G_F dq_F = dr - G_C dq_C (damped as in :func:`damped_step`, lam at
    least 1e-12 tr(G G') once joints are clamped); repeated until no free joint leaves the box
    (at most n rounds).  ``z`` (optional, [rad]) is added projected onto the null space of the
    free joints' G_F, z_F - G_F' (G_F G_F' + lam I)^-1 G_F z_F: a motion that leaves the
    predicted end point in place.  Returns (dq, any joint clamped).
    """
    n = G.shape[1]
    free = np.ones(n, bool)
    dq = np.zeros(n)
    floor = 1e-12 * max(float(np.sum(G * G)), 1.0)  # fewer free joints than rows: keep definite
    for i in range(n):
        rest = dr - linalg.matvec(G[:, ~free], dq[~free])
        lam_i = lam if i == 0 else max(lam, floor)
        if z is not None:
            rest = rest - linalg.matvec(G[:, free], z[free])
        dq[free] = damped_step(G[:, free], rest, lam_i) + (0.0 if z is None else z[free])
        out = free & ((dq < lo) | (dq > hi))
        if not out.any():
            break
        dq[out] = np.clip(dq[out], lo[out], hi[out])
        free &= ~out
        if not free.any():
            break
    return np.clip(dq, lo, hi), bool((~free).any())


@register("corridor-line",
          description="line-following closed-form step capped at the target, held Jacobian "
                      "with secant corrections")
@dataclass
class CorridorLine(Method):
    """Follow the start-target line with a held, secant-corrected Jacobian (no QP solver).

    With r_s = g(q_0), L = ||r_d - r_s||, u = (r_d - r_s) / L, the held Jacobian G and the
    observed r_k = g(q_k), progress a_k = u.(r_k - r_s), lateral offset w_k = P(r_k - r_s)
    (P = I - u u'), the predicted miss of a step of length l, p(l) = m_(k-1) max(l / l_(k-1),
    (l / l_(k-1))^2) (the last step's miss m, below, scaled from its predicted move
    l_(k-1) = ||G dq_(k-1)|| linearly or quadratically, whichever is larger; before the first
    step m = aim * corridor, l = s_0), step k aims at

        dr_k = s_k u - w_k          ("line": the point s_k ahead on the line)
        dr_k = r_d - r_k - c_k u    ("goal": once a_k + s_k + p(s_k) >= L or ||r_d - r_k|| <= s_k)

    with c_k = min(p(||r_d - r_k||), max(L - a_k, 0) / 2): no step aims past the target along
    the line (the line step is capped at the target, as corridor-qp caps its progress at
    u.(r_d - r_k)), and the goal step stops short of it by the miss it may make.  The first
    goal step (the final approach) starts from a renewed G.
    dq_k = G'(G G' + lam I)^-1 dr_k with lam = damping * tr(G G') / 3 [m^2]; with joint limits
    enforced, joints leaving them are clamped and the others re-solved (:func:`clamped_step`,
    rule "...-clamped"); then dq_k is scaled by min(1, rho_k / ||dq_k||_inf) (the joint trust
    region).  r_{k+1} = g(q_k + dq_k) is observed; the miss m_k = ||r_{k+1} - (r_k + G dq_k)||
    [m] (``lateral``: only its part across the line, in "line" steps) decides STEP 2/3:

    - STEP 3: m_k > corridor, or m_k > ||G dq_k|| / 2 (the held G no longer predicts half the
      move) -> G is renewed at q_{k+1}: a Jacobian update, always a real one
      (:meth:`System.renew_jacobian`: computed on the known system, finite differences on the
      unknown one, a fresh finite-difference estimate on the Broyden system);
    - STEP 2: else, with ``secant``, G <- G + (dr - G dq) dq' / dq'dq (Broyden's rank-one
      correction: no observation, no analytic evaluation; a secant update).  On the Broyden
      system the system's own estimate is asked at every step instead (the same rank-one
      correction from the previous step, kept by the system, counted as a secant update);
    - the controllable h: with c = clip((aim * corridor / m_k) ** power, 1/2, growth), the next
      line step is s_{k+1} = c * (the Cartesian step actually taken), in [step_min L,
      step_max L], and rho_{k+1} = c * ||dq_k||_inf in [rho_min, dq_max].  s_0 = step_first L;
      rho_0 = sqrt(aim * corridor / l) with l the largest column norm of G (a revolute joint's
      second-order term is about its lever arm times dq^2).

    Steps scale with the scenario (fractions of L; rho_0 from the arm's lever arms); the
    corridor is absolute [m] because the path deviation it bounds is judged in metres; rho and
    s cannot shrink below rho_min and step_min L (no creep).

    No step is predicted to pass the target: every step t dq is cut (t = 1, 1/2, 1/4, ...) until
    along + t u.(G dq) + 2 p(t ||G dq||) <= L + tol / 4 (the miss counted twice: the model of
    the miss is an estimate; a step with a null-space pull adds l (t ||dq||_inf)^2, l the
    largest column norm of the first G: the second-order term of a joint motion that the
    predicted end-point move does not show), unless the end point is past that already.  On a
    noisy plant (``system.noise`` > 0) the cut is left out: there the measured miss is mostly
    the noise of two readings, and the cut would shrink every step near the target until the
    stop test fires on a lucky reading (paper arm, nominal system, sigma = 0.5 mm: 67 % success
    with it against 98 % without it on 100 targets).

    Never loops forever: status ``max_iter`` at the problem's cap; when the error has not
    fallen below ``progress_ratio`` times its best of more than ``progress_window`` joint
    updates ago, G is renewed and the line is given up for the target ("goal"); the second time
    the status is ``no_progress``.  With joint limits enforced and ``rescue`` > 0 the line is
    not given up the first time a joint has reached a limit on the way (:meth:`_hit_limit`; a
    stall with every joint inside its range, a plant's noise floor say, gives it up as
    before): the rescue goes back along the joint path taken to q_0 (rule
    "retrace": the same end-point path again, so no new deviation; joint updates and
    observations, no Jacobian), then follows the line once more with the null-space pull of
    ``centering`` set to ``rescue`` (joints at their limits are what stops the line: the pull
    moves them to mid-range while the end point keeps to the line).  On the known system a
    second rescue follows if that stalls too: back again, and the line with the pull aimed at
    a configuration at the target instead (z = rescue * rho * g / ||g||_inf with g the joint
    difference to it; found on the model by :meth:`_model_solution`, counted as solver calls).
    Only the last attempt gives up the line for the target as above.  A rescue is taken only
    when the cap leaves room for the way back.  A step cut to nothing by the limits renews G, then aims at
    the target, then ends ``stalled``.  ``IKResult.step_rules[k]`` names the rule that made
    joint update k+1 (one of :data:`RULES`).

    Defaults were picked on the TUNING split of the study's scenario suite (seeds 1000-1099,
    paper arm, known system, 1-5 m lines, study/suite.py), by hand over a grid of about 20
    settings of (corridor, step_first, step_max, aim, power, growth, lateral): among those with
    median joint updates <= 48 and median Jacobian updates <= 10, the one whose median and p90
    path deviation stayed farthest below newton-adaptive's on that split.  The cap at the
    target, the margin, the relative renewal test and the fresh final approach were added
    later with the parameters kept; re-checked on the same tuning split (segment deviation,
    known system): 43.5 / 6 updates, 7.9 / 9.8 mm against newton-adaptive's 12.5 / 15.6 mm;
    Broyden system 100 % converged, 9.8 mm p90.  ``centering`` was tried on the real arms'
    tuning split (seeds 1000-1059, tol 1e-4, 0.1-0.6 and 0.6-0.9 x reach; 0.3, 1, 2, 3): it
    lowers the p90 deviation of long lines on panda, ur5 and kinova but raises it on the
    ur5 band and raises every median, with success within one scenario; it stays 0.  A pull
    to mid-range only after the line is given up (1 and 3) gained one scenario of 60 and
    added overshoot; not kept.  The rescue and the cut short of the target were chosen on the
    same real-arm tuning split (four arms, 0.1-0.6 x reach at tol 1e-3, seeds 1000-1099, and
    0.1-0.6 and 0.6-0.9 x reach at tol 1e-4, the shifted generator on seeds 1000-1049; 800
    runs): without them 93.9 % converged, 49 failures, all ``no_progress`` at joint limits;
    the line again from q_0 with pull 2 / 3 / 5 / 10 converged on 20 / 26 / 29 / 30 of the 49
    (newton-adaptive on none), so rescue = 10; going back before the line is given up (not
    after the goal steps) keeps their overshoot and deviation out of the path (overshooting
    converged runs 14 -> 7, xarm7 long p90 deviation 337 -> 25 mm); the cut with the miss
    counted once and tol / 2 left 3 overshooting runs, twice and tol / 4 none (median joint
    updates +2 to +3 on the real arms, paper arm's unchanged).  Of the 18 runs still failing,
    the line pulled toward the model's solution nearest q_0 converged on 7 with pull 3 or 10
    (1: 2); with both rescues 98.5 % converged on that split with methods.solve's compiled
    default as the search, 98.6 % with :data:`SEARCH_METHOD` (kept: no compile on first use),
    every cell >= 94 %, no overshooting run.  Reports quote the evaluation split.

    corridor : allowed miss of the prediction before G is renewed [m], > 0.
    step_first, step_max, step_min : first, largest and smallest line step, fractions of L.
    lateral : judge the miss of line steps across the line only.
    power : exponent of the step-size rule (1: the miss taken as linear in the step, 0.5:
        quadratic), in (0, 1].
    rho_min, dq_max : smallest and largest joint trust region [rad].
    growth : largest factor by which a step grows (>= 1).
    aim : target miss of the next step as a fraction of the corridor, (0, 1].
    secant : Broyden corrections of the held G between renewals.
    damping : lam relative to tr(G G') / 3, >= 0.
    centering : with joint limits enforced, a null-space motion z = centering * rho *
        clip((q_mid - q) / half range, -1, 1) toward mid-range is added to every step before
        the final approach, >= 0.
    progress_window, progress_ratio : the no-progress test (window >= 1, 0 < ratio <= 1).
    rescue : the pull of the rescue (above) in [0, 10]; 0: no rescue.
    """

    corridor: float = 0.006
    step_first: float = 0.05
    step_max: float = 0.08
    step_min: float = 1e-3
    lateral: bool = False
    power: float = 1.0
    rho_min: float = 1e-4
    growth: float = 2.0
    aim: float = 0.6
    secant: bool = True
    damping: float = 1e-6
    centering: float = 0.0
    dq_max: float = 0.5
    progress_window: int = 100
    progress_ratio: float = 0.99
    rescue: float = 10.0

    def __post_init__(self) -> None:
        for name in ("corridor", "rho_min", "dq_max"):
            positive(name, getattr(self, name))
        positive("step_max", self.step_max, at_most=1.0)
        positive("power", self.power, at_most=1.0)
        if not 0 < self.step_min <= self.step_first <= self.step_max:
            raise InvalidParameter(
                "parameters must satisfy 0 < step_min <= step_first <= step_max, got "
                f"{self.step_min}, {self.step_first}, {self.step_max}")
        if self.rho_min > self.dq_max:
            raise InvalidParameter(f"parameter rho_min={self.rho_min} exceeds dq_max={self.dq_max}")
        positive("aim", self.aim, at_most=1.0)
        if not (isinstance(self.growth, (int, float)) and self.growth >= 1):
            raise InvalidParameter(f"parameter growth must be >= 1, got {self.growth!r}")
        if not (isinstance(self.centering, (int, float)) and 0 <= self.centering <= 10):
            raise InvalidParameter(f"parameter centering must be in [0, 10], got {self.centering!r}")
        if not (isinstance(self.rescue, (int, float)) and 0 <= self.rescue <= 10):
            raise InvalidParameter(f"parameter rescue must be in [0, 10], got {self.rescue!r}")
        if not (isinstance(self.damping, (int, float)) and math.isfinite(self.damping)
                and self.damping >= 0):
            raise InvalidParameter(f"parameter damping must be >= 0, got {self.damping!r}")
        check_own_progress(self.progress_window, self.progress_ratio)

    def solve(self, problem: Problem, system: System, task: str | None = None) -> IKResult:
        self._rules: list[str] = []
        res = super().solve(problem, system, task)
        res.step_rules = tuple(self._rules)  # type: ignore[attr-defined]
        return res

    @staticmethod
    def _short_of_target(G: np.ndarray, dq: np.ndarray, u: np.ndarray, along: float, L: float,
                         tol: float, predicted_miss: Callable[[float], float],
                         lever: float = 0.0) -> float:
        """The factor t in (0, 1] (1, 1/2, 1/4, ...) for which the step t dq is predicted to
        end at most tol / 4 past the target along the line, miss included:
        along + t u.(G dq) + 2 p(t ||G dq||) + lever (t ||dq||_inf)^2 <= L + tol / 4 (``lever``
        [m]: the second-order term of the joint motion itself, given for a step with a
        null-space pull, whose joint motion the predicted end-point move does not show).  1
        when the end point is past that already (the step cannot undo it) or no halving down
        to 2^-30 meets it."""
        move = linalg.matvec(G, dq)
        adv, length, bound = linalg.dot(move, u), linalg.norm(move), L + 0.25 * tol
        if along > bound:
            return 1.0
        size = float(np.max(np.abs(dq)))
        t = 1.0
        while (along + t * adv + 2.0 * predicted_miss(t * length)
               + lever * (t * size) ** 2 > bound):
            t *= 0.5
            if t < 2.0 ** -30:
                return 1.0
        return t

    def _box(self, problem: Problem, system: System, q: np.ndarray,
             rho: float) -> tuple[np.ndarray, np.ndarray]:
        """The box lo <= dq <= hi the joint limits put on a step from q
        (:func:`methods.base.step_limits`: unbounded at a continuous joint), widened to hold
        dq = 0; unbounded without enforced limits."""
        lo, hi = np.full(q.size, -np.inf), np.full(q.size, np.inf)
        if problem.enforce_limits:
            lo, hi = step_limits(q, system.lower, system.upper, continuous_mask(system, q.size))
            lo, hi = np.minimum(lo, 0.0), np.maximum(hi, 0.0)
        return lo, hi

    def _solve(self, problem: Problem, system: System, rec: Recorder) -> tuple[Status, str]:
        r_s = rec.r[-1].copy()
        rescue = problem.enforce_limits and self.rescue > 0
        pulls = [] if not rescue else ["mid-range"] + (["a solution at the target"]
                                                       if self._model(system) else [])
        tried = 0

        def give_up() -> bool:
            """At a stall: give up the line now (no rescue left, or no joint stopped at a limit
            since the last start: a plant's noise floor or a singularity, which a rescue does
            not mend), or return for a rescue."""
            return not pulls or not self._hit_limit(system, rec.q[tried:])

        status, message = self._follow(problem, system, rec, r_s, self.centering, give_up)
        while pulls and status in (Status.NO_PROGRESS, Status.STALLED):
            if not self._hit_limit(system, rec.q[tried:]):
                break
            back = rec.joint_updates - tried
            if rec.joint_updates + back >= problem.max_iter:
                break
            what, toward = pulls.pop(0), None
            if what != "mid-range" and (toward := self._model_solution(problem, system)) is None:
                break
            # a rescue: back along the path taken to q0 (the same end-point path, so no new
            # deviation), then the line again with a null-space pull; the line is given up for
            # the target only in the last one
            self._retrace(system, rec, back)
            tried = rec.joint_updates
            status, again = self._follow(problem, system, rec, r_s, self.rescue, give_up, toward)
            message = again if status is Status.CONVERGED else (
                f"{message}; after {back} joint updates back to the start, the line again with "
                f"pull {self.rescue:g} toward {what}: {again}")
        return status, message

    @staticmethod
    def _hit_limit(system: System, qs: list[np.ndarray]) -> bool:
        """Whether a bounded joint reached its limit (within LIMIT_HIT [rad]) on the path
        ``qs``: what the rescue is for.  A stall with every joint inside its range (the noise
        floor of a plant, a singularity) takes none."""
        n = len(system.lower)
        wrap = continuous_mask(system, n)
        free = np.zeros(n, bool) if wrap is None else np.asarray(wrap, bool)
        lo, hi = np.asarray(system.lower, float), np.asarray(system.upper, float)
        for q in qs:
            hit = ((q <= lo + LIMIT_HIT) | (q >= hi - LIMIT_HIT)) & ~free
            if hit.any():
                return True
        return False

    @staticmethod
    def _model(system: System) -> Any:
        """The known system's arm model (None on any other system)."""
        return getattr(system, "arm", None) if system.kind == "known" else None

    def _retrace(self, system: System, rec: Recorder, steps: int) -> None:
        """Go back along the last ``steps`` joint updates (rule "retrace"): each earlier q of
        the path, observed."""
        for q_back in [x.copy() for x in rec.q[-steps - 1:-1]][::-1]:
            rec.step(q_back, system.observe(q_back))
            self._rules.append("retrace")

    @staticmethod
    def _model_solution(problem: Problem, system: System) -> np.ndarray | None:
        """A configuration within the limits at the target, found on the known system's model
        (:func:`methods.solve` with :data:`SEARCH_METHOD` from q_0 and from the starts of seeds
        1-8, tol/10): the one
        nearest q_0 (largest joint difference), or None (no model, or no solution).  Each
        search is counted as a solver call, its joint updates as solver iterations (planning on
        the model: the system is not observed)."""
        arm = CorridorLine._model(system)
        if arm is None:
            return None
        from .solve import solve   # (methods.solve imports the registry)

        best, gap = None, np.inf
        for seed in range(9):
            res = solve(arm, problem.target, q0=problem.q0 if seed == 0 else None, seed=seed,
                        tol=problem.tol / 10, method=SEARCH_METHOD)
            system.counts.solver_calls += 1
            system.counts.solver_iterations += int(res.counts.joint_updates)
            if res.converged:
                d = float(np.max(np.abs(joint_step(problem.q0, res.q, continuous_mask(system, res.q.size)))))
                if d < gap:
                    best, gap = np.array(res.q, float), d
        return best

    def _follow(self, problem: Problem, system: System, rec: Recorder, r_s: np.ndarray,
                centering: float, give_up: "bool | Callable[[], bool]",
                toward: np.ndarray | None = None) -> tuple[Status, str]:
        """Follow the line from r_s to the target from rec's last (q, r), with the null-space
        pull ``centering`` (the class docstring), within the problem's joint-update cap."""
        q, r = rec.q[-1], rec.r[-1]
        target = problem.target
        e0 = problem.error_norm(target - r)
        L = linalg.norm(target - r_s)
        u = (target - r_s) / L if L > 0 else np.zeros(3)
        s_lo, s_hi = self.step_min * L, self.step_max * L
        s = self.step_first * L
        G = system.renew_jacobian(q, r)                         # STEP 1
        rec.mark_renewed(system.last_jacobian)
        # first trust region: a revolute joint's second-order term is about its lever arm
        # (the column norm of G) times dq^2; aim its miss at aim * corridor
        lever = float(np.sqrt(np.max(np.sum(G * G, axis=0))))
        rho = min(self.dq_max, math.sqrt(self.aim * self.corridor / max(lever, 1e-12)))
        fresh, to_goal, approach = True, False, False
        noisy = getattr(system, "noise", 0.0) > 0.0
        watch = own_progress(problem, self.progress_window, self.progress_ratio, e0, rec.t0)
        e_before = None
        last_miss, last_move = self.aim * self.corridor, s   # the prior: a first step's aim

        def predicted_miss(length: float) -> float:
            """The last miss scaled to a step of ``length`` [m]: linearly (a Jacobian error)
            or quadratically (curvature), whichever is larger."""
            ratio = length / max(last_move, 1e-300)
            return last_miss * max(ratio, ratio * ratio)

        for k in range(rec.joint_updates, problem.max_iter):
            f = target - r
            e = problem.error_norm(f)
            if problem.met(e, e_before):
                return Status.CONVERGED, ""
            if self.diverged(problem, e, e0):
                return Status.DIVERGED, f"error {e:.3g} exceeds the divergence bound"
            d = r - r_s
            along = linalg.dot(d, u)
            # the line point s ahead, capped short of the target by the miss the step may make:
            # a capped step is the goal step, short of the target by that miss (at most half
            # the way left along the line)
            rest = max(L - along, 0.0)
            goal = (to_goal or along + s + predicted_miss(s) >= L
                    or linalg.norm(f) <= s)
            margin = min(predicted_miss(linalg.norm(f)), 0.5 * rest) if goal else 0.0
            dr = f - margin * u if goal else s * u - (d - along * u)
            if goal and not approach:
                approach = True
                if not fresh:   # the final approach starts from a fresh G
                    G = system.renew_jacobian(q, r)
                    rec.mark_renewed(system.last_jacobian)
                    fresh = True
            lam = self.damping * float(np.sum(G * G)) / 3.0
            lo, hi = self._box(problem, system, q, rho)
            try:
                z = None
                pull = 0.0 if approach else centering   # not on the final approach
                if problem.enforce_limits and pull > 0:   # null-space pull to mid-range
                    mid, half = (system.upper + system.lower) / 2, (system.upper - system.lower) / 2
                    z = pull * rho * np.clip((mid - q) / np.maximum(half, 1e-12), -1, 1)
                    wraps = continuous_mask(system, q.size)
                    if toward is not None:   # toward a configuration at the target
                        gap = joint_step(q, toward, wraps)
                        z = pull * rho * gap / max(float(np.max(np.abs(gap))), 1e-12)
                    elif wraps is not None:
                        z[wraps] = 0.0   # no mid-range without limits
                dq_free, clamped = clamped_step(G, dr, lam, lo, hi, z)
            except SingularJacobian:
                if fresh:
                    raise
                dq_free, clamped = np.zeros(q.size), False
            big = float(np.max(np.abs(dq_free)))
            dq = dq_free * (rho / big) if big > rho else dq_free
            if not noisy:   # on a noisy plant the miss is the readings' noise: no cut
                dq = dq * self._short_of_target(G, dq, u, along, L, problem.tol, predicted_miss,
                                                0.0 if z is None else lever)
            q_new = self.clip(problem, system, q + dq)
            taken = joint_step(q, q_new, continuous_mask(system, q.size))
            if not rec.moved(q, q_new) or float(np.max(np.abs(taken))) < 1e-12:
                if not fresh:            # a stale G may be what points into the limits
                    G = system.renew_jacobian(q, r)
                    rec.mark_renewed(system.last_jacobian)
                    fresh = True
                    continue
                if not to_goal:
                    to_goal = True
                    continue
                return Status.STALLED, (f"step {k + 1} is cut to nothing by the joint limits "
                                        f"at error {e:.3g}")
            dq = taken   # the step taken (a wrapped continuous joint: its short way)
            r_pred, r_prev = r + linalg.matvec(G, dq), r
            q, r = q_new, system.observe(q_new)
            rec.step(q, r, rho)
            self._rules.append(("goal" if goal else "line") + ("-clamped" if clamped else ""))
            e_before = e
            if e < problem.tol and problem.met(problem.error_norm(target - r), e):
                return Status.CONVERGED, ""   # "after_step": the step from within tol landed within tol
            miss_v = r - r_pred
            if self.lateral and not goal:
                miss_v = miss_v - linalg.dot(miss_v, u) * u
            miss = linalg.norm(miss_v)
            last_miss = linalg.norm(r - r_pred)
            last_move = linalg.norm(r_pred - r_prev)
            size = float(np.max(np.abs(dq)))
            ratio = self.aim * self.corridor / miss if miss > 0 else np.inf
            factor = min(self.growth, max(0.5, ratio ** self.power))
            used = min(1.0, linalg.norm(dr) / s) if s > 0 else 1.0
            if size >= rho * (1 - 1e-9):   # the trust region cut the step
                used *= size / max(float(np.max(np.abs(dq_free))), 1e-300)
            s = min(max(s * used * factor, s_lo), s_hi)
            rho = min(max(size * factor, self.rho_min), self.dq_max)
            if miss > self.corridor or last_miss > 0.5 * last_move:
                # STEP 3 (also a miss of half the predicted move: the held G no longer contracts)
                G = system.renew_jacobian(q, r)
                rec.mark_renewed(system.last_jacobian)
                fresh = True
            else:                                               # STEP 2
                fresh = False
                if self.secant and system.kind == "broyden":  # the system's own per-step secant
                    G = system.jacobian(q, r)
                    rec.mark_renewed(system.last_jacobian)
                    fresh = True    # the system's estimate at this q: asking again changes nothing
                elif self.secant:
                    G = system.secant_update(G, dq, r - r_prev)
                    rec.mark_renewed("secant")
            e_new = problem.error_norm(target - r)
            if (end := watch.update(e_new)) is not None:
                if end[0] is Status.NO_PROGRESS and not to_goal and (
                        give_up() if callable(give_up) else give_up):
                    # give up the line, aim at the target with a fresh G (and a fresh test)
                    to_goal = True
                    watch = own_progress(problem, self.progress_window, self.progress_ratio,
                                         e_new, rec.t0)
                    if not fresh:   # (a G renewed at this q already is fresh)
                        G = system.renew_jacobian(q, r)
                        rec.mark_renewed(system.last_jacobian)
                        fresh = True
                    continue
                return end
        if problem.met(problem.error_norm(target - r), e_before):
            return Status.CONVERGED, ""
        return Status.MAX_ITER, f"no convergence in {problem.max_iter} joint updates"
