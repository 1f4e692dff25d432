"""Trotting: a four-footed robot walked as a biped on two virtual legs (the diagonal pairs).

A trot alternates the stance between the two diagonal pairs of feet (front-left with
rear-right, front-right with rear-left). Each pair is one virtual leg whose virtual foot is
the midpoint of its two feet; the S2S stepping of :mod:`wbc.walking` then applies unchanged:

* S2S state of each horizontal axis: the COM relative to the stance pair's virtual foot, in
  the heading frame; the step ``u`` is the new virtual stance foot less the old one;
* both horizontal axes are P1 orbits (:attr:`planners.Stepping3DConfig.lateral_orbit`): the
  two virtual feet lie on the centre line, so there is no lateral step width to alternate;
* each swing foot follows the step's horizontal Bezier from its lift-off position to the
  virtual target plus its own offset from its pair's midpoint (the standing pose's, turned
  to the landing heading), and the vertical Bezier;
* the QP distributes the forces over the stance pair (point contacts) with the centre of
  pressure at their midpoint (the horizontal COM rows ask the LIP acceleration about it),
  holds the COM height at z0 above the virtual stance foot and the trunk level with the commanded heading (roll,
  pitch and yaw: without hip-yaw joints the trunk's yaw is an orientation output);
* point feet: no ankle torque to zero, no swing-foot orientation task.

Which feet pair up comes from the model (the standing foot positions in the base frame), so
nothing here names a robot. :func:`make_walking_controller` builds the controller a config
asks for (:class:`TrottingConfig`: this one; else :class:`wbc.walking.WalkingController`).
"""

from __future__ import annotations

import logging
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

import planners
from planners import Stance
from robots import RobotModel

from .controller import Gains, WbcConfig, WholeBodyController
from .qp import QPResult
from .walking import (StepRecord, WalkingConfig, WalkingController, WalkingResult, WalkingTelemetry, _model_vector,
                      rot_z, walking_wbc_config, wrap_angle, yaw_of)

log = logging.getLogger(__name__)


def trotting_wbc_config() -> WbcConfig:
    """QP gains for trotting: :func:`wbc.walking.walking_wbc_config` with stiffer swing-foot
    and COM feedback.

    Measured on the Go2, MuJoCo, adaptive-state, ``--profile 0:0:4,0.5:0:8``:

    * swing foot Kp 1000 / Kd 63 (300 / 35 before): the 0.2 s swing of a light leg lagged, the
      feet landed 2 cm short of the target and the 0.5 m/s plateau was -0.100 m/s off (with
      1000 / 63: landing error 0.7 cm, -0.029 m/s);
    * COM Kp 600 / Kd 49 (60 / 12 before): the COM sat 1.0 cm above z0 (the QP's own model
      too; standing, 6 mm above its reference), at 240 / 31 0.43 cm, at 600 / 49 0.15 cm RMS
      (max 0.83 cm; PyBullet 0.12 / 0.20 cm); the velocities moved by less than 0.003 m/s.
    """
    cfg = walking_wbc_config()
    cfg.swing_foot = Gains(SWING_KP, SWING_KD, 10.0)
    cfg.com = Gains(COM_KP, COM_KD, cfg.com.weight)
    return cfg


SWING_KP, SWING_KD = 1000.0, 63.0
COM_KP, COM_KD = 600.0, 49.0


@dataclass
class TrottingConfig(WalkingConfig):
    """A trot's gait and options: every :class:`WalkingConfig` field (``step_width`` and the
    hip-yaw and ankle options have no effect), and:

    Attributes:
        pairs: the feet of the virtual legs ``((a, b), (c, d))``: the first is the stance
            ``"left"`` (the pair with the front-left foot when derived), None: the diagonals
            derived from the standing pose.
    """

    pairs: tuple[tuple[str, str], tuple[str, str]] | None = None
    # Weight of the horizontal COM rows, whose reference is the LIP acceleration about the virtual
    # stance foot, g / z0 (c - p), without feedback: two point feet on a diagonal let the QP put
    # the centre of pressure anywhere between them, and this puts it at their midpoint, the
    # pivot the S2S state is measured from (0: the rows off, as for a biped).
    pivot_weight: float = 10.0
    wbc: WbcConfig = field(default_factory=trotting_wbc_config)

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.pivot_weight) and self.pivot_weight >= 0):
            raise ValueError(f"pivot_weight must be a finite number >= 0, got {self.pivot_weight!r}")
        if self.pairs is not None:
            if len(self.pairs) != 2 or any(len(p) != 2 for p in self.pairs) \
                    or len({f for p in self.pairs for f in p}) != 4:
                raise ValueError(f"pairs must be two pairs of four distinct feet, got {self.pairs!r}")


def diagonal_pairs(robot: RobotModel, cache) -> tuple[tuple[str, str], tuple[str, str]]:
    """The two diagonal pairs of a four-footed robot, from the feet's positions in the base
    frame at the pose of ``cache``: ``((front-left, rear-right), (front-right, rear-left))``.
    ValueError when the model has not four feet, one in each quadrant."""
    if len(robot.feet) != 4:
        raise ValueError(f"a trot needs four feet, the model has {sorted(robot.feet)}")
    base = cache.placement(cache.frame_id(robot.base_frame))
    where = {}
    for foot in robot.feet:
        p = base.rotation.T @ (cache.placement(cache.frame_id(f"{foot}-sole")).translation - base.translation)
        where[(p[0] > 0, p[1] > 0)] = foot
    if len(where) != 4:
        raise ValueError(f"a trot needs one foot in each quadrant of the base frame, got {sorted(robot.feet)}")
    return (where[(True, True)], where[(False, False)]), (where[(True, False)], where[(False, True)])


class TrottingController:
    """Trotting controller of a four-footed robot (see the module docstring).

    Same interface as :class:`wbc.walking.WalkingController`: :meth:`update` returns a
    :class:`~wbc.walking.WalkingResult` with a :class:`~wbc.walking.WalkingTelemetry` whose
    ``stance`` is the virtual leg (``left``: the first pair), ``stance_sole``, ``swing_foot``,
    ``swing_ref`` and ``swing_target`` are virtual feet (pair midpoints), and whose
    :class:`~wbc.walking.StepRecord` footholds are the virtual stance feet.

    Args:
        robot: the robot model (controller side), four feet.
        config: gait and controller options.
    """

    def __init__(self, robot: RobotModel, config: TrottingConfig | None = None) -> None:
        self.robot = robot
        self.config = cfg = config or TrottingConfig()
        self.wbc = WholeBodyController(robot, cfg.wbc)
        self.cache = self.wbc.cache
        self.cache.update(robot.q_stand, np.zeros(robot.model.nv))
        pairs = cfg.pairs if cfg.pairs is not None else diagonal_pairs(robot, self.cache)
        unknown = {f for p in pairs for f in p} - set(robot.feet)
        if unknown:
            raise ValueError(f"pairs name feet {sorted(unknown)} the model does not have ({sorted(robot.feet)})")
        #: virtual leg -> its two feet
        self.pairs: dict[str, tuple[str, str]] = {"left": tuple(pairs[0]), "right": tuple(pairs[1])}
        self.stepping = planners.Stepping3D(cfg.controller, planners.Stepping3DConfig(
            z0=cfg.z0, t_ssp=cfg.t_ssp, step_width=0.0, limits=cfg.step_limits, gain=cfg.gain,
            estimator=cfg.estimator or planners.EstimatorConfig(gamma=cfg.gamma, dead_zone=self._dead_zone()),
            safeguards=cfg.safeguards, lateral_orbit="P1"))
        self.hlip = planners.HLIPModel(cfg.z0, cfg.t_ssp)
        self.trajectories = planners.StepTrajectories(planners.StepTrajectoryConfig(z_max=cfg.z_max, z_neg=cfg.z_neg))
        self.clock = planners.GaitClock(planners.GaitTiming(cfg.t_ssp, min_impact_phase=cfg.min_impact_phase,
                                                            max_phase=cfg.max_step_phase), cfg.first_stance)
        self.impact_timer = planners.ImpactTimeEstimator(cfg.t_ssp, t_min=cfg.min_impact_phase * cfg.t_ssp)
        self.sole = {f: self.cache.frame_id(f"{f}-sole") for f in robot.feet}
        self._base = self.cache.frame_id(robot.base_frame)
        # each foot's horizontal offset from its pair's midpoint, base frame, standing pose (m, (2,))
        base = self.cache.placement(self._base)
        self._offset: dict[str, np.ndarray] = {}
        for pair in self.pairs.values():
            mid = self.virtual_foot(pair)
            for f in pair:
                self._offset[f] = (base.rotation.T @ (self.cache.placement(self.sole[f]).translation - mid))[:2]
        self.steps: list[StepRecord] = []
        self.u_cmd = np.zeros(2)
        self.x_pre = np.zeros((2, 2))
        self.x_now = np.zeros((2, 2))
        self.x_plan = np.zeros((2, 2))
        self.swing_target = np.zeros(3)
        self.swing_ref = np.zeros(3)
        self.heading = self.base_heading = self.next_heading = 0.0
        self.velocity_bias = np.array(cfg.s2s_velocity_bias, dtype=float)
        self.rz = np.eye(3)
        self.swing_start: dict[str, np.ndarray] = {}
        self.com_z_start = cfg.z0
        self._t_prev: float | None = None
        self._started = False
        self._t_start: float | None = None
        self._t_settle: float | None = None
        self._step_planned = False
        self._step_failures0 = 0
        self._stance_start = np.zeros(3)
        self.frozen_steps: dict[str, int] = {}
        self._slips: deque = deque(maxlen=10)
        self._phase = "settle"
        self._com_height_ref = 0.0

    # ------------------------------------------------------------------ geometry
    def _dead_zone(self) -> np.ndarray | float:
        return 0.0 if self.config.controller == "adaptive-output" else np.asarray(self.config.dead_zone, float)

    def virtual_foot(self, feet: tuple[str, str]) -> np.ndarray:
        """(3,) world position of the midpoint of ``feet``' soles."""
        return 0.5 * (self.cache.placement(self.sole[feet[0]]).translation
                      + self.cache.placement(self.sole[feet[1]]).translation)

    def pivot_position(self, leg: str) -> np.ndarray:
        """(3,) world position of the virtual foot of virtual leg ``leg`` (``left``/``right``)."""
        return self.virtual_foot(self.pairs[leg])

    def s2s_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(sagittal (2,), lateral (2,)) S2S states ``[p, v]`` relative to the virtual stance foot."""
        rz = self.rz
        p = rz.T @ (self.cache.com - self.pivot_position(self.clock.stance.value))
        v = rz.T @ self.cache.com_velocity
        b = self.velocity_bias
        return np.array([p[0], v[0] + b[0]]), np.array([p[1], v[1] + b[1]])

    def equilibrium_configuration(self, q: np.ndarray) -> np.ndarray:
        """q (nq,) as at rest under this controller (see :meth:`WholeBodyController.equilibrium_configuration`)."""
        return self.wbc.equilibrium_configuration(q)

    @property
    def qp_failures(self) -> int:
        return self.wbc.qp_failures

    def diagnostics(self) -> dict:
        """As :meth:`wbc.walking.WalkingController.diagnostics`."""
        return {"qp_failures": int(self.qp_failures),
                "learning": {**self.stepping.diagnostics(), "frozen_steps_by_reason": dict(self.frozen_steps)},
                "steps": len(self.steps), "estimator_updates": self.stepping.sagittal.n_updates,
                "estimator_refusals": self.stepping.sagittal.n_refused + self.stepping.lateral.n_refused}

    # ------------------------------------------------------------------ phases
    def _set_stance(self, stance: Stance | None) -> None:
        """Stance pair ``stance`` (None: all four feet); point feet: no orientation task."""
        self.wbc.set_stance(set(self.robot.feet) if stance is None else set(self.pairs[stance.value]))
        for task in self.wbc.swing_orientation.values():
            task.active = False
        self.wbc.set_zero_torque(np.zeros(self.robot.nu, dtype=bool))

    def _begin_launch(self, t: float) -> None:
        """Double support: the COM down to z0 over the first stance pair's virtual foot
        (plus ``launch_offset`` sideways), level trunk at the measured heading."""
        cfg = self.config
        self._t_start = t
        self.heading = self.base_heading = self.next_heading = yaw_of(self.cache.placement(self._base).rotation)
        self.rz = rz = rot_z(self.heading)
        stance = Stance.parse(cfg.first_stance)
        ps = rz.T @ self.pivot_position(stance.value)
        ground = float(min(self.cache.placement(i).translation[2] for i in self.sole.values()))
        c0 = rz.T @ self.cache.com
        self._launch_from = c0.copy()
        self._launch_to = np.array([c0[0], ps[1] + stance.lateral_sign * cfg.launch_offset, ground + cfg.z0])
        self._set_stance(None)
        self.wbc.set_com_weight(np.broadcast_to(cfg.wbc.com.weight, (3,)))

    def _launch(self, t: float) -> QPResult:
        T = self.config.launch_time
        s = min((t - self._t_start) / T, 1.0) if T > 0 else 1.0
        h, dh, ddh = s * s * (3 - 2 * s), 6 * s * (1 - s) / max(T, 1e-9), (6 - 12 * s) / max(T, 1e-9) ** 2
        delta = self._launch_to - self._launch_from
        rz = self.rz
        self.wbc.com.set_reference(rz @ (self._launch_from + h * delta), rz @ (dh * delta), rz @ (ddh * delta))
        self.wbc.base_orientation.set_reference(rz, np.zeros(3), np.zeros(3))
        return self.wbc.solve()

    def _start_step(self, t: float) -> None:
        """Remember where the swing feet and the COM start this step (step frame)."""
        stance = self.clock.stance
        ps = self.pivot_position(stance.value)
        self.swing_start = {f: (self.rz.T @ (self.cache.placement(self.sole[f]).translation - ps))[:2]
                            for f in self.pairs[stance.other.value]}
        self.com_z_start = float(self.cache.com[2] - ps[2])
        self._stance_start = ps
        self._step_failures0 = self.wbc.qp_failures

    # ------------------------------------------------------------------ tick
    def update(self, t: float, q: np.ndarray, v: np.ndarray, swing_contact_force: dict[str, float],
               v_des: tuple[float, float], velocity_bias: np.ndarray | None = None) -> WalkingResult:
        """One control tick (as :meth:`wbc.walking.WalkingController.update`; ``swing_contact_force``:
        foot name -> normal force, N; a step ends when the swing pair's sum exceeds
        ``touchdown_force``)."""
        if velocity_bias is not None:
            self.velocity_bias[:] = velocity_bias
        n_steps = len(self.steps)
        res = self._tick(t, q, v, swing_contact_force, v_des)
        return WalkingResult(res, self._telemetry(t, res, n_steps))

    def _telemetry(self, t: float, res: QPResult, n_steps: int) -> WalkingTelemetry:
        stance = self.clock.stance
        pivot = self.pivot_position(stance.value)
        c, s = np.cos(self.heading), np.sin(self.heading)
        rot = np.array([[c, -s], [s, c]])
        p, vel = rot @ self.x_pre[:, 0], rot @ self.x_pre[:, 1]
        predicted = np.array([pivot[0] + p[0], pivot[1] + p[1], pivot[2] + self.config.z0, vel[0], vel[1], 0.0])
        height_ref = self._com_height_ref if self._phase == "walk" else float(self.wbc.com.target[2] - pivot[2])
        new = tuple(self.steps[n_steps:])
        for step in new:
            step.theta_sagittal = _model_vector(self.stepping.sagittal.model(step.stance))
            step.theta_lateral = _model_vector(self.stepping.lateral.model(step.stance))
        return WalkingTelemetry(
            t=t, phase=self._phase, stance=stance, u_cmd=self.u_cmd.copy(), x_sagittal=self.x_now[0].copy(),
            x_lateral=self.x_now[1].copy(), swing_ref=self.swing_ref.copy(), swing_target=self.swing_target.copy(),
            predicted_state=predicted, base_heading_cmd=float(self.base_heading), solved=bool(res.solved),
            stance_sole=pivot, swing_foot=self.pivot_position(stance.other.value), com=self.cache.com.copy(),
            com_height_ref=height_ref, tau=np.array(res.tau, dtype=float), steps=new)

    def _tick(self, t: float, q: np.ndarray, v: np.ndarray, swing_contact_force: dict[str, float],
              v_des) -> QPResult:
        cfg = self.config
        t0 = time.perf_counter()
        self.cache.update(q, v)
        t_pin = time.perf_counter() - t0
        if self._t_settle is None:
            self._t_settle = t
            self.wbc.reset_references(q)
            self._set_stance(None)
        if t - self._t_settle < cfg.settle_time:
            self._phase = "settle"
            return self.wbc.solve()
        if self._t_start is None:
            self._begin_launch(t)
        if t - self._t_start < cfg.launch_time:
            self._phase = "launch"
            return self._launch(t)
        self._phase = "walk"
        vx, vy, wz = WalkingController._command(v_des)
        if not self._started:
            self.clock.reset(cfg.first_stance, t)
            self._set_stance(self.clock.stance)
            self._start_step(t)
            self.wbc.set_com_weight(cfg.pivot_weight, axes=slice(0, 2))
            self._started = True
            self._t_prev = t
        self.base_heading += wz * (t - self._t_prev)
        self._t_prev = t
        # --- gait: touchdown of the swing pair?
        swing_feet = self.pairs[self.clock.stance.other.value]
        impact = sum(swing_contact_force.get(f, 0.0) for f in swing_feet) > cfg.touchdown_force
        x_sag, x_lat = self.s2s_state()
        t_step = t - self.clock.step_start
        ended = self.clock.update(t, impact)
        if ended is not None:
            expected = self.impact_timer.value
            if cfg.impact_time == "measured":
                self.impact_timer.update(t_step)
            old = self.pivot_position(ended.value)
            new = self.pivot_position(ended.other.value)
            u_act = (self.rz.T @ (new - old))[:2]
            slip = float(np.linalg.norm((old - self._stance_start)[:2]))
            creep = float(np.median(self._slips)) if self._slips else 0.0
            self._slips.append(slip)
            clean, reason = cfg.safeguards.step_is_clean(
                qp_failures=self.wbc.qp_failures - self._step_failures0, slip=slip - creep,
                timing_error=abs(t_step - expected) / cfg.t_ssp if impact else float("inf"),
                step_index=len(self.steps) + 1)
            if not clean:
                self.frozen_steps[reason] = self.frozen_steps.get(reason, 0) + 1
            if cfg.learn_on_predicted_state:
                x_sag, x_lat = self.x_plan
            self.stepping.on_impact(x_sag, x_lat, tuple(self.u_cmd), tuple(u_act), ended, learn=clean)
            self.steps.append(StepRecord(t, ended.value, x_sag.copy(), x_lat.copy(), self.u_cmd.copy(), u_act, new,
                                         self.heading, yaw_of(self.cache.placement(self._base).rotation)))
            self.heading = self.next_heading
            self.rz = rot_z(self.heading)
            self._set_stance(self.clock.stance)
            self._start_step(t)
            self._step_planned = False
            x_sag, x_lat = self.s2s_state()
        stance = self.clock.stance
        t_step = t - self.clock.step_start
        tau_raw = t_step / cfg.t_ssp
        tau = min(tau_raw, 1.0)
        # --- S2S: predicted pre-impact state and step of the virtual leg
        self.x_now[:] = (x_sag, x_lat)
        t_impact = self.impact_timer.value
        self.x_pre[0] = self.hlip.predict_pre_impact(x_sag, t_step, t_impact)
        self.x_pre[1] = self.hlip.predict_pre_impact(x_lat, t_step, t_impact)
        if tau < cfg.step_freeze_phase or not self._step_planned:
            scale = t_impact / cfg.t_ssp
            self.u_cmd[:] = self.stepping.step_size(self.x_pre[0], self.x_pre[1], stance, (vx * scale, vy * scale))
            self.next_heading = self.base_heading + wz * max(t_impact - t_step, 0.0)
            self.x_plan[:] = self.x_pre
            self._step_planned = True
        # --- output references: each swing foot to the virtual target plus its own offset
        ps = self.pivot_position(stance.value)
        rz = self.rz
        s_hor = min(t_step / t_impact, 1.0)
        ver = self.trajectories.swing_vertical(tau_raw, cfg.t_ssp)
        # the landing heading relative to the step frame turns the feet's offsets
        turn = rot_z(wrap_angle(self.next_heading - self.heading))[:2, :2]
        refs = []
        for f in self.pairs[stance.other.value]:
            target = self.u_cmd + turn @ self._offset[f]
            hor = self.trajectories.swing_horizontal(s_hor, self.swing_start[f], target, t_impact)
            pos = ps + rz @ np.array([hor.pos[0], hor.pos[1], 0.0])
            pos[2] = ps[2] + ver.pos
            vel = rz @ np.array([hor.vel[0], hor.vel[1], ver.vel])
            acc = rz @ np.array([hor.acc[0], hor.acc[1], ver.acc])
            self.wbc.swing_position[f].set_reference(pos, vel, acc)
            refs.append(pos)
        self.swing_ref[:] = 0.5 * (refs[0] + refs[1])
        self.swing_target[:] = ps + rz @ np.array([self.u_cmd[0], self.u_cmd[1], 0.0])
        com = self.trajectories.com_height(tau, self.com_z_start, cfg.z0, cfg.t_ssp)
        self._com_height_ref = float(com.pos)
        c, dc = self.cache.com, self.cache.com_velocity
        lip = self.config.pivot_weight > 0
        acc_xy = (9.81 / cfg.z0) * (c[:2] - ps[:2]) if lip else np.zeros(2)
        self.wbc.com.set_reference(np.array([c[0], c[1], ps[2] + com.pos]), np.array([dc[0], dc[1], com.vel]),
                                   np.array([acc_xy[0], acc_xy[1], com.acc]))
        self.wbc.base_orientation.set_reference(rot_z(self.base_heading), np.array([0.0, 0.0, wz]), np.zeros(3))
        t1 = time.perf_counter()
        res = self.wbc.solve(q, v)
        res.timings.update(pinocchio=t_pin, planner=t1 - t0 - t_pin)
        return res


def make_walking_controller(robot: RobotModel, config: WalkingConfig | None = None):
    """The walking controller ``config`` asks for: a :class:`TrottingController` for a
    :class:`TrottingConfig`, else a :class:`wbc.walking.WalkingController`."""
    if isinstance(config, TrottingConfig):
        return TrottingController(robot, config)
    return WalkingController(robot, config)
