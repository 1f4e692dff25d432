"""Gait timing and the desired output trajectories of a step (swing foot, COM height).

Within a step the phase is ``tau = t / T_S`` (time since the start of single support over
its duration). Every trajectory returns its value and first and second *time*
derivatives (:class:`~planners.bezier.TrajectoryPoint`), since the task-space QP tracks
accelerations. Outside ``[0, 1]`` the phase is clipped and the end value held with zero
velocity and acceleration.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import cached_property
from typing import Optional

import numpy as np

from . import _validation as check
from .bezier import Bezier, TrajectoryPoint
from .stance import Stance

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class GaitTiming:
    """When a step ends.

    Attributes:
        t_ssp: single support duration ``T_S`` (s), > 0.
        t_dsp: double support duration after each touchdown (s), >= 0.
        switch_on_time: end the step at ``tau = max_phase`` if no impact came first.
        switch_on_impact: end the step on a detected impact (early or late touchdown).
        min_impact_phase: impacts reported before this phase are ignored (lift-off scuffs).
        max_phase: the phase at which ``switch_on_time`` ends a step without an impact, >= 1.
            1 forces the switch at ``T_S``; above 1 late impacts (downhill, a foot landing
            on a falling COM) end the step when they happen, as on the hardware.
    """

    t_ssp: float
    t_dsp: float = 0.0
    switch_on_time: bool = True
    switch_on_impact: bool = True
    min_impact_phase: float = 0.5
    max_phase: float = 1.0

    def __post_init__(self) -> None:
        check.positive(self.t_ssp, "t_ssp")
        check.nonnegative(self.t_dsp, "t_dsp")
        if not (self.switch_on_time or self.switch_on_impact):
            raise ValueError("at least one of switch_on_time and switch_on_impact must be True")
        if not 0.0 <= check.finite(self.min_impact_phase, "min_impact_phase") <= 1.0:
            raise ValueError(f"min_impact_phase must be in [0, 1], got {self.min_impact_phase!r}")
        if not check.finite(self.max_phase, "max_phase") >= 1.0:
            raise ValueError(f"max_phase must be >= 1, got {self.max_phase!r}")


class GaitClock:
    """Stance leg and step phase of a walking gait.

    Call :meth:`update` every control tick. A touchdown ends the single support phase of
    the current stance leg; after ``t_dsp`` of double support (immediately if 0) the
    stance switches to the other leg and a new step starts.
    """

    def __init__(self, timing: GaitTiming, stance: Stance | str = Stance.LEFT, t0: float = 0.0) -> None:
        self.timing = timing
        self.reset(stance, t0)

    def reset(self, stance: Stance | str = Stance.LEFT, t0: float = 0.0) -> None:
        """Start a single support phase on ``stance`` at time ``t0``."""
        self.stance = Stance.parse(stance)
        self.step_start = check.finite(t0, "t0")
        self.step_count = 0
        self.touchdown_time: Optional[float] = None

    @property
    def in_double_support(self) -> bool:
        return self.touchdown_time is not None

    def phase(self, t: float) -> float:
        """``tau = (t - step_start) / T_S`` clipped to [0, 1] (1 during double support)."""
        if self.in_double_support:
            return 1.0
        return min(max((t - self.step_start) / self.timing.t_ssp, 0.0), 1.0)

    def update(self, t: float, impact: bool = False) -> Optional[Stance]:
        """Advance to time ``t``; ``impact``: a swing-foot impact is detected now.

        Returns the stance leg whose single support just ended if a touchdown happened in
        this call (call the stepping controller's ``on_impact`` then), else None.
        """
        timing = self.timing
        ended: Optional[Stance] = None
        if not self.in_double_support:
            tau = (t - self.step_start) / timing.t_ssp
            if (timing.switch_on_time and tau >= timing.max_phase) or (
                timing.switch_on_impact and impact and tau >= timing.min_impact_phase
            ):
                ended = self.stance
                self.touchdown_time = t
                logger.debug("touchdown ending %s stance at t=%.4f (tau=%.3f)", ended.value, t, tau)
        if self.in_double_support and t - self.touchdown_time >= timing.t_dsp:
            self.stance = self.stance.other
            self.step_start = t
            self.step_count += 1
            self.touchdown_time = None
        return ended


class ImpactTimeEstimator:
    """Expected single-support duration, learned from the measured touchdown times.

    The S2S prediction ``x^- = exp(A_S (T - t)) x(t)`` assumes the impact at ``T``; a swing
    foot that strikes the ground earlier (the swing Bezier crosses the ground before its end
    at ``z_neg < 0``; a stance foot sunk into a soft contact) ends every step early, and with
    ``lam T`` large (T = 0.4 s, z0 = 0.65 m: ``e^{lam T} = 4.7``) the steps planned for the
    wrong instant drive the lateral P2 orbit unstable. The estimate is an exponential moving
    average of the measured durations, clipped to ``[t_min, t_max]``.

    ``t_max`` above the nominal lets the estimate follow steps that are late every time
    (downhill at 1 m/s on a 0.1 rad slope the swing that ends 1 cm below the stance sole
    meets the ground 3 cm lower: steps of 0.39-0.45 s at T = 0.3 s, 1.3-1.5 T); clipped at
    T the expected impact stays early and every such step looks late by 0.3-0.5 T to the
    timing gate (``Safeguards.max_timing_error`` 0.25). The walking controller passes it
    (``t_max = max_step_phase * T`` would be the clock's own bound).

    Args:
        nominal: initial estimate (s), > 0.
        rate: weight of the newest duration, in (0, 1].
        t_min: lower clip (s), in (0, nominal].
        t_max: upper clip (s), >= nominal (default: the nominal).
    """

    def __init__(self, nominal: float, rate: float = 0.2, t_min: float | None = None,
                 t_max: float | None = None) -> None:
        self.nominal = check.positive(nominal, "nominal")
        self.rate = check.finite(rate, "rate")
        if not 0.0 < self.rate <= 1.0:
            raise ValueError(f"rate must be in (0, 1], got {rate!r}")
        self.t_min = 0.5 * self.nominal if t_min is None else check.positive(t_min, "t_min")
        if self.t_min > self.nominal:
            raise ValueError(f"t_min {t_min!r} exceeds the nominal duration {nominal!r}")
        self.t_max = self.nominal if t_max is None else check.finite(t_max, "t_max")
        if self.t_max < self.nominal:
            raise ValueError(f"t_max {t_max!r} is below the nominal duration {nominal!r}")
        self.reset()

    def reset(self) -> None:
        self.value = self.nominal
        self.n = 0

    def update(self, duration: float) -> float:
        """Add one measured single-support duration (s); returns the new estimate."""
        d = min(max(check.finite(duration, "duration"), self.t_min), self.t_max)
        self.value += self.rate * (d - self.value)
        self.n += 1
        return self.value


@dataclass(frozen=True)
class StepTrajectoryConfig:
    """Bezier shapes of the step trajectories.

    Attributes:
        z_max: vertical swing Bezier peak coefficient (m); the curve peaks at about 0.68 z_max.
        z_neg: final swing height (m, < 0 to make sure the foot strikes).
        horizontal_coeffs: ``b_h`` of the horizontal swing blend.
        descent_acc, descent_speed: past the end of the swing (late impact) the foot keeps
            going down with this acceleration (m/s^2) up to this speed (m/s).
        com_coeffs: ``b_c`` of the COM height blend.
    """

    z_max: float = 0.2
    z_neg: float = -0.01
    horizontal_coeffs: tuple = (0.0, 0.0, 1.0, 1.0, 1.0)
    descent_acc: float = 5.0
    descent_speed: float = 0.5
    com_coeffs: tuple = (0.0, 0.0, 0.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        check.finite(self.z_max, "z_max")
        check.finite(self.z_neg, "z_neg")
        check.positive(self.descent_acc, "descent_acc")
        check.positive(self.descent_speed, "descent_speed")

    @property
    def vertical_coeffs(self) -> tuple:
        """``[0, 0, z_max/3, z_max, z_max, z_max/2, z_neg, z_neg]``."""
        zm, zn = self.z_max, self.z_neg
        return (0.0, 0.0, zm / 3.0, zm, zm, zm / 2.0, zn, zn)


class StepTrajectories:
    """Desired swing foot and COM height trajectories of one step."""

    def __init__(self, config: StepTrajectoryConfig = StepTrajectoryConfig()) -> None:
        self.config = config

    @cached_property
    def horizontal_curve(self) -> Bezier:
        return Bezier(self.config.horizontal_coeffs)

    @cached_property
    def vertical_curve(self) -> Bezier:
        return Bezier(self.config.vertical_coeffs)

    @cached_property
    def com_curve(self) -> Bezier:
        return Bezier(self.config.com_coeffs)

    def swing_horizontal(self, tau: float, start: float | np.ndarray, target: float | np.ndarray,
                         duration: float) -> TrajectoryPoint:
        """``y_sw^d = (1 - b_h(tau)) y_sw(0+) + b_h(tau) u`` and its time derivatives.

        ``start``: swing foot position relative to the stance foot at the start of the step;
        ``target``: the step size ``u``; scalars or arrays of equal shape (e.g. (2,) for x, y).
        ``target`` is treated as constant within the tick.
        """
        start = np.asarray(start, dtype=float)
        target = np.asarray(target, dtype=float)
        if start.shape != target.shape:
            raise ValueError(f"start and target must have the same shape, got {start.shape} and {target.shape}")
        b = _evaluate(self.horizontal_curve, tau, duration)
        if start.shape == (2,) and type(b.pos) is float:  # (x, y) every tick: the same products, as floats
            (s0, s1), (u0, u1) = start.tolist(), target.tolist()
            d0, d1 = u0 - s0, u1 - s1
            p, v, a = b
            return TrajectoryPoint(np.array([s0 + p * d0, s1 + p * d1]), np.array([v * d0, v * d1]),
                                   np.array([a * d0, a * d1]))
        delta = target - start
        return _squeeze(TrajectoryPoint(start + b.pos * delta, b.vel * delta, b.acc * delta))

    def swing_vertical(self, tau: float, duration: float) -> TrajectoryPoint:
        """Swing foot height above the ground (Bezier of :attr:`StepTrajectoryConfig.vertical_coeffs`).

        Past ``tau = 1`` (a late impact: no touchdown yet) the foot keeps going down, with an
        acceleration of ``descent_acc`` up to ``descent_speed``, until the gait ends the step.
        """
        point = _evaluate(self.vertical_curve, tau, duration)
        if tau <= 1.0:
            return point
        cfg = self.config
        dt = (tau - 1.0) * duration
        t_ramp = cfg.descent_speed / cfg.descent_acc  # time to reach the descent speed
        if dt < t_ramp:
            return TrajectoryPoint(point.pos - 0.5 * cfg.descent_acc * dt * dt, -cfg.descent_acc * dt,
                                   -cfg.descent_acc)
        drop = 0.5 * cfg.descent_acc * t_ramp * t_ramp + cfg.descent_speed * (dt - t_ramp)
        return TrajectoryPoint(point.pos - drop, -cfg.descent_speed, 0.0)

    def com_height(self, tau: float, z_start: float, z0: float, duration: float) -> TrajectoryPoint:
        """``z^d = (1 - b_c(tau)) z(0+) + b_c(tau) z0`` and its time derivatives."""
        z_start = check.finite(z_start, "z_start")
        z0 = check.positive(z0, "z0")
        b = _evaluate(self.com_curve, tau, duration)
        delta = z0 - z_start
        return TrajectoryPoint(z_start + b.pos * delta, b.vel * delta, b.acc * delta)


def _evaluate(curve: Bezier, tau: float, duration: float) -> TrajectoryPoint:
    """Curve at the clipped phase; outside [0, 1] the end value is held (zero rates)."""
    tau = check.finite(tau, "tau")
    if 0.0 <= tau <= 1.0:
        return curve.evaluate(tau, duration)
    check.positive(duration, "duration")
    return TrajectoryPoint(curve(min(max(tau, 0.0), 1.0)), 0.0, 0.0)


def _squeeze(point: TrajectoryPoint) -> TrajectoryPoint:
    return TrajectoryPoint(*(float(v) if np.ndim(v) == 0 else v for v in point))
