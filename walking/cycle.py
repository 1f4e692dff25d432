"""The step cycle of every gait: S2S foot placement (planners) realised by the task-space QP, at 1 kHz.

:class:`StepCycle` owns what every gait does the same way; a :class:`GaitGeometry` holds only
what differs between gaits (which feet a leg stands on, where its pivot is, how its swing
feet are steered): :class:`walking.biped.BipedGeometry` (a sole pivot and one swing foot) and
:class:`walking.trot.TrotGeometry` (a diagonal pair's midpoint and two swing feet).

Per control tick (:meth:`StepCycle.update`):

1. one Pinocchio pass at the measured state;
2. the phase (:data:`walking.phases.PHASE_TASKS`): settle, launch (the COM shifts towards the
   first stance leg), walk;
3. gait clock: touchdown on the swing leg's contact (after half the step) or at the end of the
   single support; at a touchdown the impact timer learns the step's duration, the safeguards
   judge the step (slip, creep, timing, QP failures), the stepping controller learns from it
   (pre-impact state, commanded and actual step), a :class:`~walking.telemetry.StepRecord` is
   kept, the heading of the new step is taken and the stance switches;
4. S2S state of each horizontal axis in the heading frame (COM relative to the stance pivot,
   yaw removed), its pre-impact prediction, and the step ``(u_x, u_y)`` from the stepping
   controller (``hlip``, ``adaptive-state`` or ``adaptive-output``), held past the freeze phase;
5. output references for the QP: the swing feet (the geometry's; their height is taken above
   the ground sloped as the last settled footholds measure it, :class:`walking.terrain.GroundSlope`,
   so that on a slope the swing ends where the foot lands), COM height (Bezier to z0 above the
   stance leg's ground point), base orientation (level, heading);
6. the QP solve: torques, with a :class:`~walking.telemetry.WalkingTelemetry` of the tick.

Nothing is robot-specific: feet, soles and motors come from the model.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque

import numpy as np

import planners
from planners import Stance
from robots import RobotModel
from robots.spatial import rot_z, wrap_angle, yaw_of
from wbc.controller import WholeBodyController
from wbc.qp import QPResult

from .config import WalkingConfig
from .phases import PHASE_TASKS
from .terrain import GroundSlope
from .telemetry import StepRecord, WalkingResult, WalkingTelemetry, model_vector

log = logging.getLogger(__name__)


def command_of(v_des) -> tuple[float, float, float]:
    """``(v_x, v_y, omega_z)`` from a 2- or 3-element command."""
    if len(v_des) not in (2, 3):
        raise ValueError(f"v_des must be (v_x, v_y) or (v_x, v_y, omega_z), got {v_des!r}")
    cmd = tuple(float(x) for x in v_des) + (0.0,) * (3 - len(v_des))
    if not all(map(math.isfinite, cmd)):
        raise ValueError(f"v_des must be finite, got {v_des!r}")
    return cmd


class GaitGeometry:
    """What a gait's legs are, for :class:`StepCycle`: the interface (the base class does nothing).

    A leg is ``"left"`` or ``"right"`` (a biped's feet; a trot's virtual legs). Built by the
    step cycle after its whole-body controller, with the cache at the standing pose.
    """

    #: the swing feet have an orientation task (False: point feet, none)
    orients_swing_feet = True

    def __init__(self, robot: RobotModel, config: WalkingConfig, wbc: WholeBodyController,
                 trajectories: planners.StepTrajectories) -> None:
        self.robot, self.config, self.wbc, self.cache = robot, config, wbc, wbc.cache
        self.trajectories = trajectories
        #: (2,) world gradient of the ground (dz/dx, dz/dy) the swing foot lands on (StepCycle sets it)
        self.ground_gradient = np.zeros(2)

    @staticmethod
    def stepping_options(config: WalkingConfig) -> dict:
        """Fields of :class:`planners.Stepping3DConfig` this gait sets (beyond the shared ones)."""
        return {"step_width": config.step_width}

    def feet(self, leg: str) -> tuple[str, ...]:
        """The feet leg ``leg`` stands on."""
        raise NotImplementedError

    def pivot_position(self, leg: str) -> np.ndarray:
        """(3,) world position of the origin of the S2S state when ``leg`` is the stance leg."""
        raise NotImplementedError

    def ground_point(self, leg: str) -> np.ndarray:
        """(3,) world position of ``leg``'s ground: the origin of the COM height and of the swing
        height, the ``stance_sole`` and ``swing_foot`` of the telemetry."""
        raise NotImplementedError

    def passive_motors(self, stance: Stance) -> np.ndarray:
        """(nu,) bool: the motors whose torque the QP holds at zero while ``stance`` stands."""
        return np.zeros(self.robot.nu, dtype=bool)

    def pivot_weight(self) -> float:
        """Weight of the horizontal COM rows while stepping (``config.pivot_weight``; 0: the
        horizontal COM left to foot placement)."""
        return self.config.pivot_weight

    def orientation_weights(self, yaw_to_hips: bool) -> tuple[np.ndarray, np.ndarray] | None:
        """(base (3,), swing (3,)) weights of the orientation tasks (None: leave them)."""
        return None

    def start_step(self, stance: Stance, pivot: np.ndarray, rz: np.ndarray) -> None:
        """Remember where the swing feet start the step (``pivot``: the stance pivot; ``rz``: the step frame)."""

    def adjust_step(self, u_cmd: np.ndarray, stance: Stance, turn: float) -> None:
        """Change the planned step ``u_cmd`` (2,) in place where the geometry needs it (``turn``: the
        landing heading relative to the step frame, rad)."""

    def com_horizontal(self, pivot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Horizontal COM reference (position, velocity, acceleration; (2,) each) while stepping:
        with ``pivot_weight`` the measured COM and velocity and the LIP acceleration about the
        stance pivot ``pivot`` (3,), ``g / z0 (c - p)``, without feedback (the centre of pressure
        at the pivot); zeros without."""
        if not self.config.pivot_weight > 0:
            return np.zeros(2), np.zeros(2), np.zeros(2)
        c, dc = self.cache.com, self.cache.com_velocity
        return c[:2], dc[:2], (planners.GRAVITY / self.config.z0) * (c[:2] - pivot[:2])

    def set_swing_references(self, stance: Stance, pivot: np.ndarray, ground: np.ndarray, rz: np.ndarray,
                             u_cmd: np.ndarray, s_hor: float, vertical: planners.TrajectoryPoint, t_impact: float,
                             heading: float, next_heading: float, base_heading: float) -> np.ndarray:
        """Set the swing tasks' references; return the (3,) swing reference the telemetry reports.

        ``pivot``, ``ground``: the stance leg's (3,); ``rz``: the step frame; ``u_cmd``: the step
        (2,); ``s_hor``: the phase of the horizontal swing (timed to reach the target at
        ``t_impact``); ``vertical``: the swing height above ``ground``; headings in rad.
        """
        raise NotImplementedError

    def steer_swing_foot(self, foot: str, start: np.ndarray, target: np.ndarray, s_hor: float, pivot: np.ndarray,
                         ground: np.ndarray, rz: np.ndarray, vertical: planners.TrajectoryPoint, t_impact: float,
                         offset: np.ndarray | None = None) -> np.ndarray:
        """Set the swing position task of ``foot``: the step's horizontal Bezier from ``start`` to
        ``target`` (step frame, about ``pivot``, (2,) each; less ``offset`` (3,), world) and the
        height ``vertical`` above ``ground``; returns the position reference (3,)."""
        hor = self.trajectories.swing_horizontal(s_hor, start, target, t_impact)
        pos = pivot + rz @ np.array([hor.pos[0], hor.pos[1], 0.0])
        if offset is not None:
            pos = pos - offset
        pos[2] = ground[2] + vertical.pos
        vel = rz @ np.array([hor.vel[0], hor.vel[1], vertical.vel])
        acc = rz @ np.array([hor.acc[0], hor.acc[1], vertical.acc])
        g = self.ground_gradient
        if g[0] != 0.0 or g[1] != 0.0:  # the height is above the sloped ground under the foot
            pos[2] += g @ (pos[:2] - ground[:2])
            vel[2] += g @ vel[:2]
            acc[2] += g @ acc[:2]
        self.wbc.swing_position[foot].set_reference(pos, vel, acc)
        return pos


class StepCycle:
    """The walking controller of one gait (see the module docstring).

    Args:
        robot: the robot model (controller side).
        config: gait and controller options.
        geometry: the gait's :class:`GaitGeometry` class.
    """

    def __init__(self, robot: RobotModel, config: WalkingConfig, geometry: type[GaitGeometry]) -> None:
        self.robot = robot
        self.config = cfg = config
        self.wbc = WholeBodyController(robot, cfg.wbc)
        self.cache = self.wbc.cache
        self.cache.update(robot.q_stand, np.zeros(robot.model.nv))
        self.trajectories = planners.StepTrajectories(planners.StepTrajectoryConfig(z_max=cfg.z_max, z_neg=cfg.z_neg))
        #: the gait's legs: what differs between gaits
        self.geometry = geometry(robot, cfg, self.wbc, self.trajectories)
        self.stepping = planners.Stepping3D(cfg.controller, planners.Stepping3DConfig(
            z0=cfg.z0, t_ssp=cfg.t_ssp, limits=cfg.step_limits, gain=cfg.gain,
            estimator=cfg.estimator or planners.EstimatorConfig(gamma=cfg.gamma, dead_zone=self._dead_zone()),
            safeguards=cfg.safeguards, **geometry.stepping_options(cfg)))
        self.hlip = planners.HLIPModel(cfg.z0, cfg.t_ssp)
        self.clock = planners.GaitClock(planners.GaitTiming(cfg.t_ssp, min_impact_phase=cfg.min_impact_phase,
                                                            max_phase=cfg.max_step_phase), cfg.first_stance)
        self.impact_timer = planners.ImpactTimeEstimator(cfg.t_ssp, t_min=cfg.min_impact_phase * cfg.t_ssp)
        self.sole = {f: self.cache.frame_id(f"{f}-sole") for f in robot.feet}
        self._base = self.cache.frame_id(robot.base_frame)
        self.steps: list[StepRecord] = []
        self.u_cmd = np.zeros(2)
        self.x_pre = np.zeros((2, 2))  # predicted pre-impact states (sagittal, lateral)
        self.x_now = np.zeros((2, 2))
        self.x_plan = np.zeros((2, 2))  # predicted pre-impact states the current step was planned on
        self.swing_target = np.zeros(3)
        self.swing_ref = np.zeros(3)
        #: heading (yaw, rad) of the current step's frame: the commanded yaw of the stance leg
        self.heading = 0.0
        #: commanded base heading (rad): the integral of the yaw-rate command
        self.base_heading = 0.0
        #: commanded heading of the swing leg at its touchdown (the next step's frame)
        self.next_heading = 0.0
        self.velocity_bias = np.array(cfg.s2s_velocity_bias, dtype=float)  # (2,), may be changed live
        self.rz = np.eye(3)  # rotation of the current step's frame (yaw ``heading``)
        self.com_z_start = cfg.z0
        self._t_prev: float | None = None
        self._started = False
        self._t_start: float | None = None
        self._t_settle: float | None = None
        self._step_planned = False
        self._step_failures0 = 0
        self._stance_start = np.zeros(3)
        #: steps not learned from, by reason (safeguards: "warmup", "qp_failure", "slip", "timing")
        self.frozen_steps: dict[str, int] = {}
        self._slips: deque = deque(maxlen=10)  # stance displacement of the last steps, m (the usual creep)
        self._phase = "settle"
        self._com_height_ref = 0.0
        self._base_rot: tuple = (None, None)  # (base heading, rot_z of it) of the last walking tick
        self._heading_rot: tuple = (None, None)  # (heading, its (2, 2) rotation) for the telemetry
        self._zero3 = np.zeros(3)
        self._zero3.flags.writeable = False
        #: feet of the last stance leg while the load transfers to the new one (see WalkingConfig.transfer_time)
        self._transfer: tuple[str, ...] = ()
        self._weight = robot.total_mass * 9.81
        #: the ground's slope from the footholds (None: level ground assumed)
        self.ground_slope = GroundSlope(cfg.ground_slope) if cfg.ground_slope is not None else None

    def _dead_zone(self) -> np.ndarray | float:
        """Dead zone per prediction-error component (state tracking only, see WalkingConfig)."""
        return 0.0 if self.config.controller == "adaptive-output" else np.asarray(self.config.dead_zone, float)

    # ------------------------------------------------------------------ geometry
    def pivot_position(self, leg: str) -> np.ndarray:
        """(3,) world position of the pivot of ``leg`` (the origin of the S2S state)."""
        return self.geometry.pivot_position(leg)

    def s2s_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(sagittal (2,), lateral (2,)) S2S states ``[p, v]`` relative to the stance pivot."""
        ps = self.pivot_position(self.clock.stance.value)
        rz = self.rz
        p0, p1, _ = (rz.T @ (self.cache.com - ps)).tolist()
        v0, v1, _ = (rz.T @ self.cache.com_velocity).tolist()
        b0, b1 = self.velocity_bias.tolist()
        return np.array([p0, v0 + b0]), np.array([p1, v1 + b1])

    # ------------------------------------------------------------------ phases
    def enter(self, phase: str, stance: Stance | None = None) -> None:
        """Ask the QP for the tasks of ``phase`` (:data:`walking.phases.PHASE_TASKS`), ``stance``
        standing (``support="stance"`` phases)."""
        tasks, geo, wbc = PHASE_TASKS[phase], self.geometry, self.wbc
        wbc.set_stance(set(self.robot.feet) if tasks.support == "all" else set(geo.feet(stance.value)))
        if not geo.orients_swing_feet:
            for task in wbc.swing_orientation.values():
                task.active = False
        passive = tasks.passive_stance_ankle and stance is not None
        wbc.set_zero_torque(geo.passive_motors(stance) if passive else np.zeros(self.robot.nu, dtype=bool))
        if tasks.com_horizontal:
            wbc.set_com_weight(np.broadcast_to(self.config.wbc.com.weight, (3,)))
        else:
            wbc.set_com_weight(geo.pivot_weight(), axes=slice(0, 2))
        weights = geo.orientation_weights(tasks.yaw_to_hips)
        if weights is not None:
            wbc.set_orientation_weights(base=weights[0], swing=weights[1])

    def _begin_launch(self, t: float) -> None:
        """Plan the launch on every foot: a slow COM shift towards the first stance leg.

        From rest with the COM midway between the legs, the first single support would fall
        away from the stance leg (a P2 orbit starts with the COM moving towards it), and the
        first step would be huge. Shifting the COM ``launch_offset`` outside the stance leg's
        ground point (and down to z0) first puts the first pre-impact state near the orbit.
        """
        cfg = self.config
        self._t_start = t
        self.heading = self.base_heading = self.next_heading = yaw_of(self.cache.placement(self._base).rotation)
        self.rz = rz = rot_z(self.heading)
        stance = Stance.parse(cfg.first_stance)
        ps = rz.T @ self.geometry.ground_point(stance.value)
        ground = float(min(self.cache.placement(i).translation[2] for i in self.sole.values()))
        c0 = rz.T @ self.cache.com
        self._launch_from = c0.copy()
        self._launch_to = np.array([c0[0], ps[1] + stance.lateral_sign * cfg.launch_offset, ground + cfg.z0])
        self.enter("launch")

    def _launch(self, t: float) -> QPResult:
        """On every foot: COM along a smoothstep (zero end velocities) to the launch point."""
        T = self.config.launch_time
        s = min((t - self._t_start) / T, 1.0) if T > 0 else 1.0
        h, dh, ddh = s * s * (3 - 2 * s), 6 * s * (1 - s) / max(T, 1e-9), (6 - 12 * s) / max(T, 1e-9) ** 2
        delta = self._launch_to - self._launch_from
        rz = self.rz
        self.wbc.com.set_reference(rz @ (self._launch_from + h * delta), rz @ (dh * delta), rz @ (ddh * delta))
        self.wbc.base_orientation.set_reference(rz, np.zeros(3), np.zeros(3))
        self.wbc.set_torso_reference(rz, np.zeros(3))
        return self.wbc.solve()

    def _start_step(self, t: float) -> None:
        """Remember where the swing feet and the COM start this step (step frame)."""
        stance = self.clock.stance
        ps = self.pivot_position(stance.value)
        self.geometry.start_step(stance, ps, self.rz)
        self.com_z_start = float(self.cache.com[2] - self.geometry.ground_point(stance.value)[2]
                                 - self._ground_under_com(stance)[0])
        self._stance_start = ps
        self._step_failures0 = self.wbc.qp_failures

    def _ground_under_com(self, stance: Stance) -> tuple[float, float]:
        """Height (m) and its rate (m/s) of the sloped ground under the COM relative to the stance
        leg's ground point, where ``com_height_over_slope`` and a slope is estimated (else 0)."""
        g = self.geometry.ground_gradient
        if not self.config.com_height_over_slope or (g[0] == 0.0 and g[1] == 0.0):
            return 0.0, 0.0
        c = self.cache.com
        return (float(g @ (c[:2] - self.geometry.ground_point(stance.value)[:2])),
                float(g @ self.cache.com_velocity[:2]))

    # ------------------------------------------------------------------ interface
    def equilibrium_configuration(self, q: np.ndarray) -> np.ndarray:
        """q (nq,) with the springs deflected as at rest under this controller (start the engine
        there: see :meth:`WholeBodyController.equilibrium_configuration`)."""
        return self.wbc.equilibrium_configuration(q)

    @property
    def qp_failures(self) -> int:
        """QP solves that failed so far."""
        return self.wbc.qp_failures

    def diagnostics(self) -> dict:
        """What the run's summary reports of the controller: QP failures, the learning
        diagnostics of the stepping controller (with the steps not learned from, by reason),
        the number of steps, and the sagittal estimator's updates and both estimators' refusals."""
        return {"qp_failures": int(self.qp_failures),
                "learning": {**self.stepping.diagnostics(), "frozen_steps_by_reason": dict(self.frozen_steps)},
                "steps": len(self.steps), "estimator_updates": self.stepping.sagittal.n_updates,
                "estimator_refusals": self.stepping.sagittal.n_refused + self.stepping.lateral.n_refused}

    def update(self, t: float, q: np.ndarray, v: np.ndarray, swing_contact_force: dict[str, float],
               v_des: tuple[float, float], velocity_bias: np.ndarray | None = None) -> WalkingResult:
        """One control tick: the torques and the tick's :class:`WalkingTelemetry`.

        Args:
            t: time, s.
            q, v: measured state (nq,), (nv,) (Pinocchio conventions).
            swing_contact_force: foot name -> total normal force on its contact points, N; a
                step ends when the swing leg's feet carry more than ``touchdown_force`` together.
            v_des: commanded ``(v_x, v_y)`` (m/s) or ``(v_x, v_y, omega_z)`` (m/s, rad/s) in the
                heading frame; the heading of each step is yawed by the commanded turn.
            velocity_bias: (2,) bias (heading frame, m/s) added to the COM velocity of the S2S
                state from this tick on (the E4 experiment); None keeps the last one
                (initially ``config.s2s_velocity_bias``).
        """
        if velocity_bias is not None:
            self.velocity_bias[:] = velocity_bias
        n_steps = len(self.steps)
        res = self._tick(t, q, v, swing_contact_force, v_des)
        return WalkingResult(res, self._telemetry(t, res, n_steps), self.cache)

    def _telemetry(self, t: float, res: QPResult, n_steps: int) -> WalkingTelemetry:
        """The telemetry of the tick that just ran (``n_steps``: the steps before it)."""
        stance = self.clock.stance
        pivot = self.pivot_position(stance.value)  # the origin of the S2S state
        if self._heading_rot[0] != self.heading:  # (it changes at touchdowns)
            c, s = np.cos(self.heading), np.sin(self.heading)
            self._heading_rot = (self.heading, np.array([[c, -s], [s, c]]))
        rot = self._heading_rot[1]
        p0, p1 = (rot @ self.x_pre[:, 0]).tolist()
        v0, v1 = (rot @ self.x_pre[:, 1]).tolist()
        c0, c1, c2 = pivot.tolist()
        predicted = np.array([c0 + p0, c1 + p1, c2 + self.config.z0, v0, v1, 0.0])
        sole = self.geometry.ground_point(stance.value).copy()
        if self._phase == "walk":
            height_ref = self._com_height_ref
        else:
            height_ref = float(self.wbc.com.target[2] - sole[2])
        new = tuple(self.steps[n_steps:])
        for step in new:
            step.theta_sagittal = model_vector(self.stepping.sagittal.model(step.stance))
            step.theta_lateral = model_vector(self.stepping.lateral.model(step.stance))
        return WalkingTelemetry(
            t=t, phase=self._phase, stance=stance, u_cmd=self.u_cmd.copy(), x_sagittal=self.x_now[0].copy(),
            x_lateral=self.x_now[1].copy(), swing_ref=self.swing_ref.copy(), swing_target=self.swing_target.copy(),
            predicted_state=predicted, base_heading_cmd=float(self.base_heading), solved=bool(res.solved),
            stance_sole=sole, swing_foot=self.geometry.ground_point(stance.other.value).copy(),
            com=self.cache.com.copy(), com_height_ref=height_ref, tau=np.array(res.tau, dtype=float), steps=new)

    # ------------------------------------------------------------------ tick
    def _touchdown(self, t: float, t_step: float, impact: bool, ended: Stance,
                   x_sag: np.ndarray, x_lat: np.ndarray) -> None:
        """The step of ``ended`` is over: time it, judge it, learn from it, record it, switch."""
        cfg = self.config
        expected = self.impact_timer.value
        if cfg.impact_time == "measured":
            self.impact_timer.update(t_step)
        old = self.pivot_position(ended.value)
        new = self.pivot_position(ended.other.value)
        u_act = (self.rz.T @ (new - old))[:2]
        if self.ground_slope is not None:  # the foot that stood the step is a settled foothold
            self.ground_slope.add(old)
            self.geometry.ground_gradient = self.ground_slope.estimate()
            log.debug("t=%.3f ground gradient %s", t, self.geometry.ground_gradient)
        # safeguards: was this a clean step of the S2S map?
        slip = float(np.linalg.norm((old - self._stance_start)[:2]))
        creep = float(np.median(self._slips)) if self._slips else 0.0
        self._slips.append(slip)
        clean, reason = cfg.safeguards.step_is_clean(
            qp_failures=self.wbc.qp_failures - self._step_failures0,
            slip=slip - creep,
            timing_error=abs(t_step - expected) / cfg.t_ssp if impact else float("inf"),
            step_index=len(self.steps) + 1)
        if not clean:
            self.frozen_steps[reason] = self.frozen_steps.get(reason, 0) + 1
        # Learn on the S2S state the step was planned on (the predicted end-of-step state
        # of the last re-plan), so that the learned map is the one the controller inverts.
        if cfg.learn_on_predicted_state:
            x_sag, x_lat = self.x_plan
        self.stepping.on_impact(x_sag, x_lat, tuple(self.u_cmd), tuple(u_act), ended, learn=clean)
        self.steps.append(StepRecord(t, ended.value, x_sag.copy(), x_lat.copy(), self.u_cmd.copy(), u_act, new,
                                     self.heading, yaw_of(self.cache.placement(self._base).rotation)))
        # the new stance leg landed with the commanded heading: the new step's frame
        self.heading = self.next_heading
        self.rz = rot_z(self.heading)
        self.enter("walk", self.clock.stance)
        self._begin_transfer(ended)
        self._start_step(t)
        self._step_planned = False

    def _begin_transfer(self, ended: Stance) -> None:
        """Keep the feet of ``ended`` (the leg that stood the step) in contact while the load
        transfers (``transfer_time`` > 0): lower force bound 0, upper bound the weight."""
        self._end_transfer()
        if not self.config.transfer_time > 0:
            return
        old = self.geometry.feet(ended.value)
        new = self.geometry.feet(ended.other.value)
        self._transfer = tuple(old)
        self._transfer_bounds = {f: (self.wbc.contacts[f].f_min, self.wbc.contacts[f].f_max) for f in old}
        for f in old:
            self.wbc.contacts[f].f_min = 0.0
            self.wbc.contacts[f].f_max = self._weight
        self.wbc.set_stance(set(new) | set(old))

    def _transfer_tick(self, t_step: float) -> None:
        """The old stance feet's force bound ramped down over ``transfer_time``; released at its end."""
        s = t_step / self.config.transfer_time
        if s >= 1.0:
            self._end_transfer()
            self.wbc.set_stance(set(self.geometry.feet(self.clock.stance.value)))
            return
        for f in self._transfer:
            self.wbc.contacts[f].f_max = (1.0 - s) * self._weight

    def _end_transfer(self) -> None:
        """Give the old stance feet their force bounds back (their contacts' activity is the caller's)."""
        for f in self._transfer:
            self.wbc.contacts[f].f_min, self.wbc.contacts[f].f_max = self._transfer_bounds[f]
        self._transfer = ()

    def _tick(self, t: float, q: np.ndarray, v: np.ndarray, swing_contact_force: dict[str, float],
              v_des: tuple[float, float]) -> QPResult:
        cfg, geo = self.config, self.geometry
        t0 = time.perf_counter()
        self.cache.update(q, v)
        t_pin = time.perf_counter() - t0
        if self._t_settle is None:  # quiet stance first: the springs load up and settle
            self._t_settle = t
            self.wbc.reset_references(q)
            self.enter("settle")
        if t - self._t_settle < cfg.settle_time:
            self._phase = "settle"
            return self.wbc.solve()
        if self._t_start is None:
            self._begin_launch(t)
        if t - self._t_start < cfg.launch_time:
            self._phase = "launch"
            return self._launch(t)
        self._phase = "walk"
        vx, vy, wz = command_of(v_des)
        if not self._started:
            self.clock.reset(cfg.first_stance, t)
            self.enter("walk", self.clock.stance)
            self._start_step(t)
            self._started = True
            self._t_prev = t
        # the commanded base heading turns at the commanded rate
        self.base_heading += wz * (t - self._t_prev)
        self._t_prev = t
        # --- gait: touchdown of the swing leg?
        swing_feet = geo.feet(self.clock.stance.other.value)
        impact = sum(swing_contact_force.get(f, 0.0) for f in swing_feet) > cfg.touchdown_force
        x_sag, x_lat = self.s2s_state()
        t_step = t - self.clock.step_start
        ended = self.clock.update(t, impact)
        if ended is not None:
            self._touchdown(t, t_step, impact, ended, x_sag, x_lat)
            x_sag, x_lat = self.s2s_state()
        stance = self.clock.stance
        t_step = t - self.clock.step_start
        if self._transfer:
            self._transfer_tick(t_step)
        tau_raw = t_step / cfg.t_ssp  # > 1 while a late touchdown is awaited
        tau = min(tau_raw, 1.0)
        # --- S2S: predicted pre-impact state and step
        self.x_now[0] = x_sag
        self.x_now[1] = x_lat
        t_impact = self.impact_timer.value
        if not all(map(math.isfinite, self.x_now.ravel().tolist())):
            self.hlip.predict_pre_impact(x_sag, t_step, t_impact)  # raises the error naming the state
            self.hlip.predict_pre_impact(x_lat, t_step, t_impact)
        # hlip.predict_pre_impact of both axes, the transition to the impact computed once
        to_impact = self.hlip.ssp_transition(max(t_impact - t_step, 0.0))
        # the flow about the pivot the learned offset stands for (H-LIP's shift is 0)
        d_sag, d_lat = self.stepping.pivot_shifts() if cfg.predict_with_offset else (0.0, 0.0)
        self.x_pre[0] = planners.shifted_flow(to_impact, x_sag, d_sag)
        self.x_pre[1] = planners.shifted_flow(to_impact, x_lat, d_lat)
        if tau < cfg.step_freeze_phase or not self._step_planned:
            # Desired steps u* = v T of the S2S orbit, with the step period that is walked: the
            # velocity from foot placement is the step length over the measured duration.
            scale = t_impact / cfg.t_ssp
            self.u_cmd[:] = self.stepping.step_size(self.x_pre[0], self.x_pre[1], stance, (vx * scale, vy * scale))
            # the swing leg lands with the base heading expected at the impact
            self.next_heading = self.base_heading + wz * max(t_impact - t_step, 0.0)
            geo.adjust_step(self.u_cmd, stance, wrap_angle(self.next_heading - self.heading))
            self.x_plan[:] = self.x_pre
            self._step_planned = True
        # --- output references
        ps = self.pivot_position(stance.value)
        ground = geo.ground_point(stance.value)
        rz = self.rz
        # the horizontal swing is timed to reach the target at the expected impact
        s_hor = min(t_step / t_impact, 1.0)
        ver = self.trajectories.swing_vertical(tau_raw, cfg.t_ssp)
        self.swing_ref[:] = geo.set_swing_references(stance, ps, ground, rz, self.u_cmd, s_hor, ver, t_impact,
                                                     self.heading, self.next_heading, self.base_heading)
        self.swing_target[:] = ps + rz @ np.array([self.u_cmd[0], self.u_cmd[1], 0.0])
        com = self.trajectories.com_height(tau, self.com_z_start, cfg.z0, cfg.t_ssp)
        self._com_height_ref = float(com.pos)
        pos, vel, acc = geo.com_horizontal(ps)
        dz, dvz = self._ground_under_com(stance)
        self.wbc.com.set_reference(np.array([pos[0], pos[1], ground[2] + dz + com.pos]),
                                   np.array([vel[0], vel[1], com.vel + dvz]), np.array([acc[0], acc[1], com.acc]))
        if self._base_rot[0] != self.base_heading:  # (it turns only with a yaw-rate command)
            self._base_rot = (self.base_heading, rot_z(self.base_heading))
        omega = np.array([0.0, 0.0, wz])
        self.wbc.base_orientation.set_reference(self._base_rot[1], omega, self._zero3)
        self.wbc.set_torso_reference(self._base_rot[1], omega)
        # --- QP
        t1 = time.perf_counter()
        res = self.wbc.solve(q, v)
        res.timings.update(pinocchio=t_pin, planner=t1 - t0 - t_pin)
        return res
