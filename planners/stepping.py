"""Stepping controllers (foot placement from the S2S state) behind one interface.

Three controllers, built by name with :func:`make_stepping_controller`:

- ``"hlip"``: the fixed H-LIP model, ``u = u* + K (x - x*)``, no learning;
- ``"adaptive-state"``: state tracking on a learned ``x+ = A x + B u + C``:
  ``x* = (I - A)^-1 (B u* + C)``, ``u = u* + K (x - x*)``, ``K`` the deadbeat (or LQR) gain
  of the current estimate, recomputed after every accepted update;
- ``"adaptive-output"``: output tracking; also learns the actual step
  ``y = D x + E u + F`` (``Theta`` is 4x3) and commands ``u = K x + k_f r + b_f`` so that
  the equilibrium *actual* step equals ``r = u*``.

Each supports a P1 orbit (one model; used for the sagittal axis) or a P2 orbit (one model
per stance leg, each learned only from the steps taken from its own stance; used for the
lateral axis). Data flow at every touchdown (:meth:`SteppingController.on_impact`):
``phi_k = [x_{k-1}; u_{k-1}; 1]`` with the previous pre-impact state and commanded step,
``z_k = x_k`` (state tracking) or ``[x_k; y_{k-1}]`` (output tracking).
"""

from __future__ import annotations

import logging
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace
from typing import ClassVar, NamedTuple, Optional, Sequence

import numpy as np

from . import _validation as check
from .estimators import EstimatorConfig, ParameterEstimator, make_estimator
from .hlip import GRAVITY, HLIPModel
from .horizon import HorizonPlanner
from .safeguards import Safeguards
from .s2s import (
    DEFAULT_COND_MAX,
    S2SModel,
    deadbeat_gain,
    is_controllable,
    is_well_conditioned,
    lqr_gain,
    p1_orbit_state,
    p1_output_feedforward,
    p2_orbit_states,
    p2_output_feedforward,
    p2_step_sizes,
    split_feedforward,
)
from .stance import Stance

logger = logging.getLogger(__name__)

ORBITS = ("P1", "P2")
GAINS = ("deadbeat", "lqr")
MAX_TRIPS_KEPT = 200  # touchdowns kept per guard in SteppingController.trips


@dataclass(frozen=True)
class StepLimits:
    """Step-size limits (m). Sagittal: ``|u| <= sagittal_max``. Lateral: ``|u|`` in
    ``[lateral_min, lateral_max]`` with the sign of the stance leg (left stance steps right)."""

    sagittal_max: float = 1.0
    lateral_min: float = 0.06
    lateral_max: float = 0.6

    def __post_init__(self) -> None:
        check.positive(self.sagittal_max, "sagittal_max")
        check.nonnegative(self.lateral_min, "lateral_min")
        check.positive(self.lateral_max, "lateral_max")
        if self.lateral_min > self.lateral_max:
            raise ValueError(f"lateral_min {self.lateral_min!r} exceeds lateral_max {self.lateral_max!r}")

    def clip_sagittal(self, u: float) -> float:
        """``u`` clipped to ``[-sagittal_max, sagittal_max]``."""
        return min(max(u, -self.sagittal_max), self.sagittal_max)

    def clip_lateral(self, u: float, stance: Stance | str) -> float:
        """``u`` clipped to the lateral range of the stance leg's side."""
        sign = Stance.parse(stance).lateral_sign
        return sign * min(max(sign * u, self.lateral_min), self.lateral_max)


@dataclass(frozen=True)
class SteppingConfig:
    """Configuration of one axis' stepping controller.

    Attributes:
        hlip: H-LIP of the axis (z0, durations, g): the nominal / initial model.
        orbit: ``"P1"`` (sagittal) or ``"P2"`` (lateral, leg-dependent models).
        step_width: P2 lateral foot spacing when stepping in place (m).
        gain: ``"deadbeat"`` (Ackermann, ``(A + B K)^2 = 0``) or ``"lqr"``.
        lqr_Q, lqr_R: LQR weights (``Q (2, 2)``, ``R > 0``).
        limits: step-size limits (P1: sagittal, P2: lateral), None for none.
        estimator: estimator method, gain and safeguards (adaptive controllers).
        cond_max: condition number above which a learned matrix counts as singular.
        safeguards: learning safeguards (default off: the paper's plain laws; the walking
            controller turns them on).
    """

    hlip: HLIPModel
    orbit: str = "P1"
    step_width: float = 0.3
    gain: str = "deadbeat"
    lqr_Q: tuple = ((1.0, 0.0), (0.0, 1.0))
    lqr_R: float = 10.0
    limits: Optional[StepLimits] = field(default_factory=StepLimits)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    cond_max: float = DEFAULT_COND_MAX
    safeguards: Safeguards = field(default_factory=Safeguards.off)

    def __post_init__(self) -> None:
        if not isinstance(self.safeguards, Safeguards):
            raise ValueError(f"safeguards must be a planners.Safeguards, got {self.safeguards!r}")
        if not isinstance(self.hlip, HLIPModel):
            raise ValueError(f"hlip must be an HLIPModel, got {self.hlip!r}")
        if self.orbit not in ORBITS:
            raise ValueError(f"orbit must be one of {list(ORBITS)}, got {self.orbit!r}")
        if self.gain not in GAINS:
            raise ValueError(f"gain must be one of {list(GAINS)}, got {self.gain!r}")
        check.nonnegative(self.step_width, "step_width")
        check.array(self.lqr_Q, (2, 2), "lqr_Q")
        check.positive(self.lqr_R, "lqr_R")
        check.positive(self.cond_max, "cond_max")


class LegPlan(NamedTuple):
    """Plan for the steps taken from one stance (one entry for P1).

    ``x_target (2,)``: target pre-impact state (``x*``, or the closed-loop equilibrium for
    output tracking); ``u_ref``: desired step ``u*`` (= output reference ``r``);
    ``feedforward``: ``w = k_f r + b_f`` (output tracking; 0 for state tracking).
    """

    x_target: np.ndarray
    u_ref: float
    feedforward: float = 0.0


class SteppingController(ABC):
    """Common interface of the stepping controllers (see the module docstring).

    Call :meth:`step_size` as often as wanted (every control tick, with the predicted
    pre-impact state) and :meth:`on_impact` once per touchdown.
    """

    #: controller name used by :func:`make_stepping_controller`
    name: ClassVar[str]
    #: whether the model is learned online
    adaptive: ClassVar[bool] = True
    #: whether the actual step is learned too (Theta (4, 3) instead of (4, 2))
    with_output: ClassVar[bool] = False

    def __init__(self, config: SteppingConfig) -> None:
        if not isinstance(config, SteppingConfig):
            raise ValueError(f"config must be a SteppingConfig, got {config!r}")
        self.config = config
        self._p2 = config.orbit == "P2"
        self._n_slots = 2 if self._p2 else 1
        self._Q = np.asarray(config.lqr_Q, dtype=float)
        self.reset()

    # --- lifecycle ----------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the learned models, the step history and the diagnostics."""
        nominal = self.config.hlip.model
        self._models = [nominal] * self._n_slots
        self._gains = [self._gain(nominal)] * self._n_slots
        self._estimators: list[ParameterEstimator] = []
        self._validated: list[Optional[tuple]] = [None] * self._n_slots
        guard = self.config.safeguards
        if self.adaptive:
            theta0 = nominal.theta(self.with_output)
            est = self.config.estimator
            clip = guard.error_bounds(self.with_output)
            if clip is not None and est.error_clip is None:
                est = replace(est, error_clip=clip)
            self._estimators = [make_estimator(theta0, est, self._validator(i), guard.projector(theta0))
                                for i in range(self._n_slots)]
        # the H-LIP controller of the same axis: the fallback step (safeguards.fallback)
        self._fallback = (HLIPController(replace(self.config, safeguards=Safeguards.off()))
                          if self.adaptive and guard.enabled and guard.fallback and self.config.limits is not None
                          else None)
        self.n_fallback = 0
        self.n_frozen = 0
        self.n_horizon = 0
        #: touchdown index -> nothing; per guard the touchdowns (since the reset) it tripped on
        self.trips: dict[str, list[int]] = {}
        self._touchdowns = 0
        # recent prediction error (normalised, averaged over the last steps) of the learned
        # model and of H-LIP on the same steps, per slot: the fallback's trust test
        self._err_learned = [0.0] * self._n_slots
        self._err_nominal = [0.0] * self._n_slots
        self._horizon = (HorizonPlanner(self.config.hlip, guard.horizon, guard.crossover_margin)
                         if self.adaptive and guard.enabled and guard.horizon >= 2 and self.config.limits is not None
                         else None)
        self._version = 0
        self._plan_cache: Optional[tuple[float, int, list[LegPlan]]] = None
        self._prev: Optional[tuple[np.ndarray, float, float, int]] = None
        self._pivot_shift = 0.0
        self._shift_fits = [0.0] * self._n_slots  # the latest fit of each stance's model
        self.last_prediction_error: Optional[np.ndarray] = None
        self.last_target: Optional[np.ndarray] = None
        self.last_step: Optional[float] = None

    # --- control ------------------------------------------------------------------------
    def step_size(self, x: np.ndarray, stance: Stance | str | None = None, v_des: float = 0.0) -> float:
        """Step size ``u`` (m) for the pre-impact state ``x (2,)`` of the current step.

        Args:
            x: (predicted) pre-impact state ``[p, v]`` at the end of this stance.
            stance: current stance leg; required for P2 (selects the model and the side of
                the lateral limits), ignored for P1.
            v_des: desired mean velocity of the axis (m/s).
        """
        x = check.array(x, (2,), "x")
        stance = self._stance(stance)
        slot = self._slot(stance)
        plan = self._plan(check.finite(v_des, "v_des"))[slot]
        u = self._command(slot, x, plan)
        limits = self.config.limits
        if limits is not None:
            clipped = limits.clip_lateral(u, stance) if self._p2 else limits.clip_sagittal(u)
            if clipped != u:  # infeasible learned step
                fallback = None
                if self._fallback is not None and not self._trusted(slot):
                    u_h = self._fallback._command(slot, x, self._fallback._plan(v_des)[slot])
                    if (limits.clip_lateral(u_h, stance) if self._p2 else limits.clip_sagittal(u_h)) == u_h:
                        fallback = u_h  # H-LIP's, feasible, and the learned model is not the better one
                if fallback is not None:
                    clipped = fallback
                    self.n_fallback += 1
                    self._trip("fallback")
                elif self._horizon is not None:  # plan the next steps within the limits
                    planned = self._horizon.plan(x, stance, slot, self._models, self._plan(v_des),
                                                 [self._command(i, p.x_target, p) for i, p in
                                                  enumerate(self._plan(v_des))], limits, self._p2)
                    if planned is not None:
                        clipped = limits.clip_lateral(planned, stance) if self._p2 else limits.clip_sagittal(planned)
                        self.n_horizon += 1
                        self._trip("horizon")
            u = clipped
        self.last_target = plan.x_target
        self.last_step = u
        return u

    def on_impact(self, x_pre: np.ndarray, u_cmd: float, u_actual: Optional[float] = None,
                  stance: Stance | str | None = None, learn: bool = True) -> None:
        """Record a touchdown and learn from the previous step.

        Args:
            x_pre: measured pre-impact state ``x_k (2,)`` at the end of this stance.
            u_cmd: step size commanded for this touchdown (the last :meth:`step_size`).
            u_actual: step size actually realised (measured after touchdown); default ``u_cmd``.
            stance: the stance leg of the step that just ended (required for P2).
            learn: False: the step that just ended was abnormal (slip, QP failure, odd
                timing: see :class:`planners.Safeguards`); the sample it closes is not used.
        """
        x_pre = check.array(x_pre, (2,), "x_pre")
        u_cmd = check.finite(u_cmd, "u_cmd")
        y = u_cmd if u_actual is None else check.finite(u_actual, "u_actual")
        slot = self._slot(self._stance(stance))
        if self._prev is not None:
            x_prev, u_prev, y_prev, prev_slot = self._prev
            if self._p2 and prev_slot == slot:
                logger.warning("P2 stance did not alternate (%s twice); step not used for learning", stance)
            elif not learn:
                if self.adaptive:
                    self.n_frozen += 1
            else:
                phi = np.array([x_prev[0], x_prev[1], u_prev, 1.0])
                z = np.array([x_pre[0], x_pre[1], y_prev]) if self.with_output else x_pre
                if self.adaptive:
                    self._score(prev_slot, phi, x_pre)
                    estimator = self._estimators[prev_slot]
                    projected = estimator.n_projected
                    if estimator.update(phi, z):
                        self._adopt_validated(prev_slot)
                    if estimator.n_projected > projected:
                        self._trip("projection", f"Theta held at its bounds (C = {estimator.theta[3, :2]})")
                    self.last_prediction_error = estimator.last_error  # of the model used so far
                else:
                    self.last_prediction_error = z - self._models[prev_slot].theta(self.with_output).T @ phi
        self._prev = (x_pre, u_cmd, y, slot)
        self._touchdowns += 1
        self._update_pivot_shift()

    # --- safeguards: trust, trips ------------------------------------------------------
    #: weight of the newest step in the recent prediction errors of the trust test
    TRUST_RATE: ClassVar[float] = 0.25

    def _score(self, slot: int, phi: np.ndarray, x_next: np.ndarray) -> None:
        """Update the recent prediction errors of the learned model (the one used so far) and
        of H-LIP for the sample ``phi (4,) -> x_next (2,)`` of ``slot``, each error
        normalised by the error clip (m, m/s) and summed over the two components."""
        scale = np.asarray(self.config.safeguards.error_clip, dtype=float)
        nominal = self.config.hlip.model
        e_learned = x_next - self._models[slot].theta()[:, :2].T @ phi
        e_nominal = x_next - nominal.theta()[:, :2].T @ phi
        r = self.TRUST_RATE
        self._err_learned[slot] += r * (float(np.sum(np.abs(e_learned) / scale)) - self._err_learned[slot])
        self._err_nominal[slot] += r * (float(np.sum(np.abs(e_nominal) / scale)) - self._err_nominal[slot])

    def _trusted(self, slot: int) -> bool:
        """Whether the learned model of ``slot`` predicts the recent steps better than H-LIP
        (by the factor ``Safeguards.fallback_trust``): then no H-LIP fallback."""
        trust = self.config.safeguards.fallback_trust
        return trust > 0 and self._err_learned[slot] < trust * self._err_nominal[slot]

    def _trip(self, guard: str, detail: str = "") -> None:
        """Record (once per touchdown) and log that ``guard`` acted during this step."""
        steps = self.trips.setdefault(guard, [])
        if steps and steps[-1] == self._touchdowns:
            return
        if len(steps) < MAX_TRIPS_KEPT:
            steps.append(self._touchdowns)
        if self.config.safeguards.log_trips:
            logger.info("safeguard %s (%s axis) tripped on the step after touchdown %d%s", guard,
                        "lateral" if self._p2 else "P1", self._touchdowns, f": {detail}" if detail else "")

    # --- introspection ------------------------------------------------------------------
    def model(self, stance: Stance | str = Stance.LEFT) -> S2SModel:
        """Current model used from ``stance`` (A, B, C and D, E, F)."""
        return self._models[self._slot(self._stance(stance))]

    def pivot_shift(self) -> float:
        """Pivot shift ``delta`` (m) of the step being walked: the learned model's correction
        to H-LIP, as a moved pivot (0 for H-LIP and before the first touchdown).

        A steady horizontal force ``F`` on the LIP is a pivot moved by ``delta = F z0 / (m
        g)`` (see :mod:`planners.safeguards`; a COM the model misplaces does the same): the
        flow over a stance is ``x(t) = Phi(t) (x + [delta, 0]) - [delta, 0]`` and the S2S map
        gains ``(A_H - I) [delta, 0]^T``. For the step that began at the last touchdown
        (regressor ``phi = [x_pre, u, 1]``, the model of the stance that ended), ``delta`` is
        the least-squares fit of the learned model's prediction less H-LIP's, ``(Theta -
        Theta_H)^T phi``, by that direction: the pre-impact state predicted about the moved
        pivot (:meth:`planners.HLIPModel.predict_pre_impact` with ``pivot_shift``) is then
        the learned model's at the step's end. It is a fit at the operating point rather
        than of ``C`` alone, since stepping in place does not excite ``A``, ``B`` and ``C``
        apart. P2: the mean of the latest fits of both stances' models, since a force moves
        both pivots alike, while what differs between the legs is the P2 orbit's own
        asymmetry (on the nominal Cassie the two legs' fits alternate by +-0.05-0.10 m about
        zero; taken one by one they moved the planned foothold within each step and doubled
        the landing error). Updated at each touchdown.
        """
        return self._pivot_shift

    def _update_pivot_shift(self) -> None:
        if not self.adaptive or self._prev is None:
            return
        x_prev, u_prev, _, slot = self._prev
        phi = np.array([x_prev[0], x_prev[1], u_prev, 1.0])
        nominal = self.config.hlip.model
        r = (self._models[slot].theta()[:, :2] - nominal.theta()[:, :2]).T @ phi
        d0, d1 = nominal.A[0, 0] - 1.0, nominal.A[1, 0]
        self._shift_fits[slot] = (d0 * r[0] + d1 * r[1]) / (d0 * d0 + d1 * d1)
        self._pivot_shift = float(sum(self._shift_fits) / self._n_slots)

    def gain(self, stance: Stance | str = Stance.LEFT) -> np.ndarray:
        """Current feedback gain ``K (2,)`` for ``stance``."""
        return self._gains[self._slot(self._stance(stance))].copy()

    def plan(self, v_des: float, stance: Stance | str = Stance.LEFT) -> LegPlan:
        """Target pre-impact state, desired step and feedforward for ``stance`` at ``v_des``."""
        return self._plan(check.finite(v_des, "v_des"))[self._slot(self._stance(stance))]

    def target(self, v_des: float, stance: Stance | str = Stance.LEFT) -> np.ndarray:
        """Target pre-impact state ``x* (2,)`` for ``stance`` at ``v_des``."""
        return self.plan(v_des, stance).x_target.copy()

    def feedforward(self, v_des: float, stance: Stance | str = Stance.LEFT) -> tuple[float, float]:
        """``(k_f, b_f)`` of ``u = K x + k_f r + b_f`` (output tracking; (0, 0) otherwise)."""
        p = self.plan(v_des, stance)
        return split_feedforward(p.feedforward, p.u_ref)

    @property
    def estimators(self) -> tuple[ParameterEstimator, ...]:
        """The estimators (one for P1, left/right for P2; empty if not adaptive)."""
        return tuple(self._estimators)

    @property
    def n_updates(self) -> int:
        """Accepted model updates (all legs)."""
        return sum(e.n_updates for e in self._estimators)

    @property
    def n_refused(self) -> int:
        """Refused model updates (all legs)."""
        return sum(e.n_refused for e in self._estimators)

    # --- internals ----------------------------------------------------------------------
    def _stance(self, stance: Stance | str | None) -> Optional[Stance]:
        if stance is None:
            if self._p2:
                raise ValueError("stance is required with a P2 orbit, got None")
            return None
        return Stance.parse(stance)

    def _slot(self, stance: Optional[Stance]) -> int:
        return int(self._p2 and stance is Stance.RIGHT)

    def _gain(self, model: S2SModel) -> np.ndarray:
        if self.config.gain == "lqr":
            return lqr_gain_2x2(model.A, model.B, self._Q, self.config.lqr_R)
        return deadbeat_gain(model.A, model.B)

    def _validator(self, slot: int):
        """Validity check of a candidate Theta for ``slot``: refuses updates that break the
        controller ((A, B) uncontrollable, no fixed point, no gain or feedforward).

        What it derives for a candidate that passes (model, gain, plans at the last
        requested speed; feasibility does not depend on the speed) is kept in
        ``self._validated[slot]`` and adopted by :meth:`_adopt_validated`.
        """

        def valid(theta: np.ndarray) -> bool:
            cond_max = self.config.cond_max
            m = S2SModel.from_theta(theta)
            if not is_controllable(m.A, m.B, cond_max):
                return False
            models, gains = list(self._models), list(self._gains)
            models[slot] = m
            other_A = models[1 - slot].A if self._p2 else np.eye(2)
            if not is_well_conditioned(np.eye(2) - other_A @ m.A, cond_max):
                return False
            v_des = 0.0 if self._plan_cache is None else self._plan_cache[0]
            try:
                gains[slot] = self._gain(m)
                plans = self._make_plans(models, gains, v_des)
            except (ValueError, np.linalg.LinAlgError):
                return False
            nominal = self.config.hlip.model
            if not self.config.safeguards.gain_is_robust(nominal.A, nominal.B, gains[slot]):
                return False
            self._validated[slot] = (theta, m, gains[slot], v_des, plans)
            return True

        return valid

    def _adopt_validated(self, slot: int) -> None:
        """Switch to the estimate just accepted by the estimator of ``slot``."""
        theta, model, gain, v_des, plans = self._validated[slot]
        assert np.array_equal(theta, self._estimators[slot].theta)
        self._models[slot] = model
        self._gains[slot] = gain
        self._version += 1
        self._plan_cache = (v_des, self._version, plans)

    def _plan(self, v_des: float) -> list[LegPlan]:
        cache = self._plan_cache
        if cache is None or cache[0] != v_des or cache[1] != self._version:
            cache = (v_des, self._version, self._make_plans(self._models, self._gains, v_des))
            self._plan_cache = cache
        return cache[2]

    def _references(self, v_des: float) -> list[float]:
        """Desired steps ``u*`` per slot."""
        period = self.config.hlip.period
        if self._p2:
            return list(p2_step_sizes(v_des, period, self.config.step_width))
        return [v_des * period]

    @abstractmethod
    def _make_plans(self, models: Sequence[S2SModel], gains: Sequence[np.ndarray], v_des: float) -> list[LegPlan]:
        """Plans per slot for ``v_des`` with the given models and gains."""

    @abstractmethod
    def _command(self, slot: int, x: np.ndarray, plan: LegPlan) -> float:
        """Unclipped step size."""


class StateTrackingController(SteppingController):
    """Adaptive state tracking: ``u = u* + K (x - x*)`` on the learned ``(A, B, C)``."""

    name = "adaptive-state"

    def _make_plans(self, models, gains, v_des):
        refs = self._references(v_des)
        if self._p2:
            xs = p2_orbit_states(models[0], models[1], refs[0], refs[1])
        else:
            xs = (p1_orbit_state(models[0], refs[0]),)
        return [LegPlan(check.frozen(x), u) for x, u in zip(xs, refs)]

    def _command(self, slot, x, plan):
        return float(plan.u_ref + self._gains[slot] @ (x - plan.x_target))


class HLIPController(StateTrackingController):
    """H-LIP stepping: state tracking on the fixed H-LIP model (no learning)."""

    name = "hlip"
    adaptive = False


class OutputTrackingController(SteppingController):
    """Adaptive output tracking: ``u = K x + k_f r + b_f`` with ``r = u*``, so that the
    equilibrium actual step ``y = D x + E u + F`` of the learned model equals ``u*``."""

    name = "adaptive-output"
    with_output = True

    def _make_plans(self, models, gains, v_des):
        refs = self._references(v_des)
        if self._p2:
            ws = p2_output_feedforward(models[0], models[1], gains[0], gains[1], refs[0], refs[1])
            xs = p2_orbit_states(models[0].closed_loop(gains[0]), models[1].closed_loop(gains[1]), ws[0], ws[1])
        else:
            k_f, b_f = p1_output_feedforward(models[0], gains[0], refs[0])
            ws = (k_f * refs[0] + b_f,)
            xs = (p1_orbit_state(models[0].closed_loop(gains[0]), ws[0]),)
        return [LegPlan(check.frozen(x), r, w) for x, r, w in zip(xs, refs, ws)]

    def _command(self, slot, x, plan):
        return float(self._gains[slot] @ x + plan.feedforward)


_CONTROLLERS: dict[str, type[SteppingController]] = {
    cls.name: cls for cls in (HLIPController, StateTrackingController, OutputTrackingController)
}
CONTROLLER_NAMES = tuple(_CONTROLLERS)



def lqr_gain_2x2(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: float, tol: float = 1e-13,
                 max_iter: int = 60) -> np.ndarray:
    """:func:`planners.s2s.lqr_gain` for the 2-state, 1-input S2S pair, in plain floats.

    The Riccati solution ``P`` comes from the structure-preserving doubling iteration
    (``A_k+1 = A_k W^-1 A_k``, ``G_k+1 = G_k + A_k W^-1 G_k A_k^T``,
    ``H_k+1 = H_k + A_k^T H_k W^-1 A_k`` with ``W = I + G_k H_k``, ``G_0 = B B^T / R``,
    ``H_0 = Q``; ``H_k -> P`` quadratically), then ``K = -(R + B^T P B)^-1 B^T P A``. It
    runs in about 20 us where ``scipy.linalg.solve_discrete_are`` takes 0.3-10 ms (its
    LAPACK calls on 2x2 matrices, worse with several BLAS threads), and the validity
    check of every touchdown calls it. Falls back to :func:`lqr_gain` when the iteration
    does not converge or its Riccati residual is not small.

    Args:
        A: (2, 2), B: (2,), Q: (2, 2) symmetric positive semi-definite, R: > 0.

    Returns:
        K (2,).
    """
    a00, a01, a10, a11 = np.asarray(A, dtype=float).reshape(4).tolist()
    b0, b1 = np.asarray(B, dtype=float).reshape(2).tolist()
    q00, q01, q10, q11 = np.asarray(Q, dtype=float).reshape(4).tolist()
    r = float(R)
    if not (r > 0 and all(map(math.isfinite, (a00, a01, a10, a11, b0, b1, q00, q01, q10, q11)))):
        return lqr_gain(A, B, Q, R)  # its checks raise the error
    q01 = q10 = 0.5 * (q01 + q10)
    # A_k, G_k (symmetric), H_k (symmetric)
    x00, x01, x10, x11 = a00, a01, a10, a11
    g00, g01, g11 = b0 * b0 / r, b0 * b1 / r, b1 * b1 / r
    h00, h01, h11 = q00, q01, q11
    converged = False
    for _ in range(max_iter):
        # W = I + G H
        w00, w01 = 1.0 + g00 * h00 + g01 * h01, g00 * h01 + g01 * h11
        w10, w11 = g01 * h00 + g11 * h01, 1.0 + g01 * h01 + g11 * h11
        det = w00 * w11 - w01 * w10
        if not (abs(det) > 1e-300 and math.isfinite(det)):
            break
        i00, i01, i10, i11 = w11 / det, -w01 / det, -w10 / det, w00 / det
        # V1 = W^-1 A_k, V2 = W^-1 G_k
        v00, v01 = i00 * x00 + i01 * x10, i00 * x01 + i01 * x11
        v10, v11 = i10 * x00 + i11 * x10, i10 * x01 + i11 * x11
        u00, u01 = i00 * g00 + i01 * g01, i00 * g01 + i01 * g11
        u10, u11 = i10 * g00 + i11 * g01, i10 * g01 + i11 * g11
        # G += A_k (W^-1 G) A_k^T
        t00, t01 = x00 * u00 + x01 * u10, x00 * u01 + x01 * u11
        t10, t11 = x10 * u00 + x11 * u10, x10 * u01 + x11 * u11
        ng00 = g00 + t00 * x00 + t01 * x01
        ng01 = g01 + 0.5 * ((t00 * x10 + t01 * x11) + (t10 * x00 + t11 * x01))
        ng11 = g11 + t10 * x10 + t11 * x11
        # H += A_k^T H (W^-1 A_k)
        s00, s01 = h00 * v00 + h01 * v10, h00 * v01 + h01 * v11
        s10, s11 = h01 * v00 + h11 * v10, h01 * v01 + h11 * v11
        d00 = x00 * s00 + x10 * s10
        d01 = 0.5 * ((x00 * s01 + x10 * s11) + (x01 * s00 + x11 * s10))
        d11 = x01 * s01 + x11 * s11
        # A_k+1 = A_k W^-1 A_k
        x00, x01, x10, x11 = (x00 * v00 + x01 * v10, x00 * v01 + x01 * v11,
                              x10 * v00 + x11 * v10, x10 * v01 + x11 * v11)
        g00, g01, g11 = ng00, ng01, ng11
        h00, h01, h11 = h00 + d00, h01 + d01, h11 + d11
        scale = abs(h00) + abs(h11) + 2.0 * abs(h01)
        if not math.isfinite(scale):
            break
        if abs(d00) + abs(d11) + 2.0 * abs(d01) <= tol * scale:
            converged = True
            break
    if converged:
        p00, p01, p11 = h00, h01, h11
        # K = -(B^T P A) / (R + B^T P B)
        pb0, pb1 = p00 * b0 + p01 * b1, p01 * b0 + p11 * b1
        den = r + b0 * pb0 + b1 * pb1
        k = (-(pb0 * a00 + pb1 * a10) / den, -(pb0 * a01 + pb1 * a11) / den)
        # Riccati residual: P - (A^T P A - A^T P B K' + Q) with the closed loop A + B K
        c00, c01, c10, c11 = a00 + b0 * k[0], a01 + b0 * k[1], a10 + b1 * k[0], a11 + b1 * k[1]
        # P = c^T P c + Q + r k k^T  (Joseph form of the DARE)
        e00 = c00 * (p00 * c00 + p01 * c10) + c10 * (p01 * c00 + p11 * c10) + q00 + r * k[0] * k[0] - p00
        e01 = c00 * (p00 * c01 + p01 * c11) + c10 * (p01 * c01 + p11 * c11) + q01 + r * k[0] * k[1] - p01
        e11 = c01 * (p00 * c01 + p01 * c11) + c11 * (p01 * c01 + p11 * c11) + q11 + r * k[1] * k[1] - p11
        if abs(e00) + abs(e11) + 2.0 * abs(e01) <= 1e-9 * (abs(p00) + abs(p11) + 2.0 * abs(p01)) and \
                max(abs(c00 + c11), abs(c00 * c11 - c01 * c10)) < 2.0:
            return np.array(k)
    return lqr_gain(A, B, Q, R)

def make_stepping_controller(name: str, config: SteppingConfig) -> SteppingController:
    """Build the stepping controller ``name`` (one of :data:`CONTROLLER_NAMES`)."""
    try:
        cls = _CONTROLLERS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown stepping controller {name!r}; valid names: {list(CONTROLLER_NAMES)}") from None
    return cls(config)


@dataclass(frozen=True)
class Stepping3DConfig:
    """Shared parameters of a sagittal P1 + lateral P2 controller pair.

    ``lateral_orbit``: ``"P2"`` (a biped: the feet alternate sides, one model per stance) or
    ``"P1"`` (one lateral model for both stances, limits ``|u| <= sagittal_max``: a trot,
    whose two virtual feet, the midpoints of the diagonal pairs, lie on the centre line).
    """

    z0: float = 0.75
    t_ssp: float = 0.3
    t_dsp: float = 0.0
    g: float = GRAVITY
    step_width: float = 0.3
    gain: str = "deadbeat"
    limits: Optional[StepLimits] = field(default_factory=StepLimits)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    safeguards: Safeguards = field(default_factory=Safeguards.off)
    lateral_orbit: str = "P2"

    def __post_init__(self) -> None:
        if self.lateral_orbit not in ORBITS:
            raise ValueError(f"lateral_orbit must be one of {list(ORBITS)}, got {self.lateral_orbit!r}")

    def axis_config(self, orbit: str) -> SteppingConfig:
        """The per-axis configuration (``orbit`` "P1" or "P2")."""
        return SteppingConfig(HLIPModel(self.z0, self.t_ssp, self.t_dsp, self.g), orbit=orbit,
                              step_width=self.step_width, gain=self.gain, limits=self.limits,
                              estimator=self.estimator, safeguards=self.safeguards)


class Stepping3D:
    """3-D stepping: a sagittal P1 and a lateral P2 (or P1) controller sharing z0 and durations.

    Args:
        name: controller name for both axes, or ``(sagittal_name, lateral_name)``.
        config: shared parameters.
    """

    def __init__(self, name: str | tuple[str, str] = "hlip", config: Stepping3DConfig = Stepping3DConfig()) -> None:
        sagittal_name, lateral_name = (name, name) if isinstance(name, str) else name
        self.config = config
        self.sagittal = make_stepping_controller(sagittal_name, config.axis_config("P1"))
        self.lateral = make_stepping_controller(lateral_name, config.axis_config(config.lateral_orbit))

    def step_size(self, x_sagittal: np.ndarray, x_lateral: np.ndarray, stance: Stance | str,
                  v_des: tuple[float, float]) -> tuple[float, float]:
        """Steps ``(u_x, u_y)`` from the S2S states ``(2,)`` of both axes and ``v_des = (v_x, v_y)``."""
        vx, vy = _pair(v_des, "v_des")
        return (self.sagittal.step_size(x_sagittal, stance, vx),
                self.lateral.step_size(x_lateral, stance, vy))

    def on_impact(self, x_sagittal: np.ndarray, x_lateral: np.ndarray, u_cmd: tuple[float, float],
                  u_actual: Optional[tuple[float, float]], stance: Stance | str, learn: bool = True) -> None:
        """Touchdown ending ``stance``: pre-impact states, commanded and actual ``(u_x, u_y)``
        (``u_actual`` None: as commanded); ``learn=False``: an abnormal step, not learned from."""
        ux, uy = _pair(u_cmd, "u_cmd")
        ax, ay = (None, None) if u_actual is None else _pair(u_actual, "u_actual")
        self.sagittal.on_impact(x_sagittal, ux, ax, stance, learn)
        self.lateral.on_impact(x_lateral, uy, ay, stance, learn)

    def pivot_shifts(self) -> tuple[float, float]:
        """``(delta_x, delta_y)`` (m): :meth:`SteppingController.pivot_shift` of both axes."""
        return self.sagittal.pivot_shift(), self.lateral.pivot_shift()

    def reset(self) -> None:
        self.sagittal.reset()
        self.lateral.reset()

    def diagnostics(self) -> dict:
        """Learning counters per axis: samples, accepted, refused and projected updates, steps
        not learned from (safeguards) and ticks that took the H-LIP fallback step."""
        out = {}
        for axis, c in (("sagittal", self.sagittal), ("lateral", self.lateral)):
            out[axis] = {"updates": c.n_updates, "refused": c.n_refused,
                         "samples": sum(e.n_samples for e in c.estimators),
                         "projected": sum(e.n_projected for e in c.estimators),
                         "frozen_steps": c.n_frozen, "fallback_ticks": c.n_fallback,
                         "horizon_ticks": c.n_horizon,
                         # the touchdowns after which each guard acted (the first 200)
                         "guard_trips": {k: list(v) for k, v in c.trips.items()}}
        return out


def _pair(value, name: str) -> tuple[float, float]:
    if type(value) is tuple and len(value) == 2:  # (the walking controller's, every tick)
        a, b = value
        if type(a) is float and type(b) is float and math.isfinite(a) and math.isfinite(b):
            return a, b
    arr = check.array(value, (2,), name)
    return float(arr[0]), float(arr[1])
