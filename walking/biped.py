"""A biped's walk: two feet named ``left`` and ``right``, each a leg of the step cycle.

What differs from the other gaits (:class:`BipedGeometry`): the S2S origin is the stance
sole's pivot (the point of a line foot under its passive ankle, else the sole centre); one
swing foot follows the step's Bezier (timed to the expected impact) to the target less its
own pivot offset, turns from its lift-off yaw to the landing heading and is kept level (or
parallel to the stance foot); the lateral step is widened so that the feet never cross; the
stance ankle may be passive; the hip-yaw outputs (the paper's stance and swing hip yaw) turn
the base and the swing foot to their headings and own those yaws.

:class:`WalkingController` is the step cycle (:class:`walking.cycle.StepCycle`) with this geometry.
"""

from __future__ import annotations

import numpy as np

import planners
from planners import Stance
from robots import RobotModel
from robots.spatial import rot_z, wrap_angle, yaw_of
from wbc.controller import WholeBodyController, joint_axis, leg_chain

from .config import WalkingConfig
from .cycle import GaitGeometry, StepCycle

LEGS = ("left", "right")


class BipedGeometry(GaitGeometry):
    """A biped's legs: one foot each (see the module docstring)."""

    def __init__(self, robot: RobotModel, config: WalkingConfig, wbc: WholeBodyController,
                 trajectories: planners.StepTrajectories) -> None:
        super().__init__(robot, config, wbc, trajectories)
        cfg, cache = config, self.cache
        self.sole = {f: cache.frame_id(f"{f}-sole") for f in LEGS}
        self.ankle_motor = {f: self._ankle_motor(f) for f in LEGS}
        # foot body frames (the swing-orientation task frames) and their standing orientations
        self._foot_body = {f: cache.frame_id(wbc.swing_orientation[f].frame) for f in LEGS}
        self._foot_rot0 = {f: cache.placement(i).rotation.copy() for f, i in self._foot_body.items()}
        self._base = cache.frame_id(robot.base_frame)
        self._pivot_offset = {f: self._pivot(f) if cfg.s2s_origin == "pivot" else np.zeros(3) for f in LEGS}
        self._pivots: dict[str, tuple] = {}  # leg -> ((cache stamp, leg), pivot position (3,))
        # contact points of each foot about its pivot, horizontal, standing pose (m, (k, 2))
        self.foot_points = {f: np.array([(cache.placement(cache.frame_id(c)).translation
                                          - self.pivot_position(f))[:2] for c in robot.feet[f]])
                            for f in LEGS}
        if wbc.leg_yaw is not None:
            iq = wbc.leg_yaw.iq
            lo, hi = robot.model.lowerPositionLimit[iq], robot.model.upperPositionLimit[iq]
            margin = np.minimum(cfg.yaw_limit_margin, (hi - lo) / 4)
            self._yaw_lo, self._yaw_hi = lo + margin, hi - margin
            self._yaw_targets, self._yaw_weights = np.zeros(len(iq)), np.zeros(len(iq))
        self.swing_start = np.zeros(2)
        self._swing_yaw_start = 0.0
        self._clearance: tuple = (None, 0.0)  # ((stance, turn), the lateral step they need)

    # ------------------------------------------------------------------ setup
    def _ankle_motor(self, foot: str) -> int:
        """Index (in the torque vector) of the actuated joint closest to the foot."""
        actuated = list(self.robot.actuated_joints)
        for joint in leg_chain(self.robot, foot):
            if self.robot.model.names[joint] in actuated:
                return actuated.index(self.robot.model.names[joint])
        raise ValueError(f"no actuated joint drives foot {foot!r}")

    def _pivot(self, foot: str) -> np.ndarray:
        """(3,) the stance pivot of ``foot`` in its sole frame (at the standing pose).

        With the stance ankle passive, the ground force of a line foot passes through the ankle
        axis: the pivot is the point of the contact line under that axis. A foot with an ankle
        torque, or not a line contact, pivots about its sole centre (zero offset).
        """
        points = self.robot.feet[foot]
        if not self.config.zero_stance_ankle_torque or len(points) != 2:
            return np.zeros(3)
        model, data = self.robot.model, self.cache.data
        joint = model.getJointId(self.robot.actuated_joints[self.ankle_motor[foot]])
        axis = joint_axis(model, data, joint)
        origin = data.oMi[joint].translation
        front, back = (self.cache.placement(self.cache.frame_id(c)).translation for c in points)
        line = front - back
        a = np.array([line[:2], -axis[:2]]).T  # back + s line = origin + t axis, in the ground plane
        if abs(np.linalg.det(a)) < 1e-9 * np.linalg.norm(line) * (np.linalg.norm(axis) + 1e-12):
            return np.zeros(3)
        s = np.linalg.solve(a, (origin - back)[:2])[0]
        sole = self.cache.placement(self.sole[foot])
        offset = sole.rotation.T @ (back + s * line - sole.translation)
        offset[2] = 0.0
        return offset

    # ------------------------------------------------------------------ legs
    def feet(self, leg: str) -> tuple[str, ...]:
        return (leg,)

    def pivot_position(self, leg: str) -> np.ndarray:
        """(3,) world position of the pivot of foot ``leg`` (see :attr:`WalkingConfig.s2s_origin`);
        computed once per state of the cache (the same array until the cache's next update: read it,
        do not write it)."""
        key = (self.cache.stamp, leg)
        hit = self._pivots.get(leg)
        if hit is not None and hit[0] == key:
            return hit[1]
        cache, fid = self.cache, self.sole[leg]
        pivot = cache.translation(fid) + cache.rotation(fid) @ self._pivot_offset[leg]
        self._pivots[leg] = (key, pivot)
        return pivot

    def ground_point(self, leg: str) -> np.ndarray:
        """(3,) world position of foot ``leg``'s sole."""
        return self.cache.translation(self.sole[leg])

    def passive_motors(self, stance: Stance) -> np.ndarray:
        """The stance ankle, where ``zero_stance_ankle_torque``."""
        mask = np.zeros(self.robot.nu, dtype=bool)
        if self.config.zero_stance_ankle_torque:
            mask[self.ankle_motor[stance.value]] = True
        return mask

    def orientation_weights(self, yaw_to_hips: bool) -> tuple[np.ndarray, np.ndarray]:
        """The config's weights; with ``yaw_to_hips``, the yaw rows of the base and swing-foot
        orientation tasks off where a hip-yaw output takes them over.

        With hip-yaw outputs, the pelvis yaw and the swing foot's yaw are theirs alone (the
        paper's output set: stance hip yaw, swing hip yaw; no pelvis or swing-foot yaw output).
        The base orientation and swing-foot orientation tasks keep their roll and pitch rows;
        their yaw rows get weight 0. Two tasks on one yaw, with other gains and other
        measurements of it, fought in the QP: on Cassie the COM sat 6-7 cm above z0, the
        pelvis rolled 6.4 deg and pitched 7.3 deg, 5 % of the ticks saturated a motor, and the
        adaptive controllers fell on plants they were not built from (randomized plant 3 at
        2.6 s). With the yaw rows off: COM 0.5 cm from z0, roll 2.3 deg, pitch 1.6 deg, no
        saturation (E1, MuJoCo; the weights of :func:`walking.config.walking_wbc_config`).
        Without hip-yaw joints (no ``leg_yaw`` task), or with an output's weight set to 0 in
        the config, the orientation task it would replace keeps its yaw row.
        """
        cfg = self.config
        base = np.broadcast_to(np.asarray(cfg.wbc.base_orientation.weight, float), (3,)).copy()
        swing = np.broadcast_to(np.asarray(cfg.wbc.swing_foot_orientation.weight, float), (3,)).copy()
        task = self.wbc.leg_yaw
        if yaw_to_hips and task is not None and task.active and cfg.hip_yaw_owns_yaw:
            if cfg.stance_yaw_weight > 0:
                base[2] = 0.0
            if cfg.swing_yaw_weight > 0:
                swing[2] = 0.0
        return base, swing

    def start_step(self, stance: Stance, pivot: np.ndarray, rz: np.ndarray) -> None:
        """The swing foot's pivot relative to the stance pivot (step frame) and its yaw."""
        pw = self.pivot_position(stance.other.value)
        self.swing_start = (rz.T @ (pw - pivot))[:2]
        self._swing_yaw_start = self._foot_yaw(stance.other.value)

    def _foot_yaw(self, foot: str) -> float:
        """Yaw (rad) of ``foot`` relative to its standing orientation."""
        return yaw_of(self.cache.rotation(self._foot_body[foot]) @ self._foot_rot0[foot].T)

    def adjust_step(self, u_cmd: np.ndarray, stance: Stance, turn: float) -> None:
        """The lateral step widened so that the feet do not cross (:meth:`clear_stance_foot`)."""
        u_cmd[1] = self.clear_stance_foot(u_cmd[1], stance, turn)

    def clear_stance_foot(self, u_y: float, stance: Stance, turn: float) -> float:
        """Lateral step ``u_y`` (m) widened so that the swing foot, landing turned by ``turn``
        (rad) relative to the step frame, keeps ``lateral_min`` from the stance foot.

        Both feet are their contact points about their pivots (standing pose, step frame);
        every swing point must be on the swing side of every stance point by ``lateral_min``.
        """
        key = (stance, turn)
        if self._clearance[0] == key:  # (the same stance and turn: the same need)
            need = self._clearance[1]
            sign = stance.lateral_sign
            return u_y if sign * u_y >= need else sign * need
        sign = stance.lateral_sign  # the side the swing foot lands on
        rot = rot_z(turn)[:2, :2]
        stance_y = self.foot_points[stance.value][:, 1]
        swing_y = (self.foot_points[stance.other.value] @ rot.T)[:, 1]
        need = self.config.step_limits.lateral_min + max(np.max(sign * stance_y) - np.min(sign * swing_y), 0.0)
        self._clearance = (key, need)
        return u_y if sign * u_y >= need else sign * need

    def set_swing_references(self, stance: Stance, pivot: np.ndarray, ground: np.ndarray, rz: np.ndarray,
                             u_cmd: np.ndarray, s_hor: float, vertical: planners.TrajectoryPoint, t_impact: float,
                             heading: float, next_heading: float, base_heading: float) -> np.ndarray:
        """The swing sole (the pivot's swing less the swing foot's pivot offset), its orientation
        and the hip-yaw outputs; returns the swing sole reference (3,)."""
        cfg, cache = self.config, self.cache
        swing = stance.other.value
        offset = cache.rotation(self.sole[swing]) @ self._pivot_offset[swing]
        pos = self.steer_swing_foot(swing, self.swing_start, u_cmd, s_hor, pivot, ground, rz, vertical, t_impact,
                                    offset)
        # swing foot yaw: from its lift-off yaw to the landing heading (smoothstep over the swing)
        blend = s_hor * s_hor * (3.0 - 2.0 * s_hor)
        swing_heading = self._swing_yaw_start + blend * wrap_angle(next_heading - self._swing_yaw_start)
        swing_rot = self._foot_rot0[swing]
        if cfg.swing_orientation == "stance":  # the ground under the stance foot, heading included
            floor = cache.rotation(self._foot_body[stance.value]) @ self._foot_rot0[stance.value].T
            swing_rot = rot_z(swing_heading - yaw_of(floor)) @ floor @ swing_rot
        else:
            swing_rot = rot_z(swing_heading) @ swing_rot
        self.wbc.swing_orientation[swing].set_reference(swing_rot, np.zeros(3), np.zeros(3))
        self._set_yaw_references(stance, base_heading, swing_heading)
        return pos

    def _set_yaw_references(self, stance: Stance, base_heading: float, swing_heading: float) -> None:
        """Hip-yaw output references: base yaw to ``base_heading`` (stance leg), swing foot yaw
        to ``swing_heading`` (swing leg), rad.

        Turning a leg's yaw joint by ``dq`` turns its foot relative to the base by
        ``sign * dq``. The stance foot is fixed, so the stance joint turns the base
        (``dq = sign (yaw_base - base_heading)``); the swing joint turns the swing foot
        (``dq = sign (swing_heading - yaw_foot)``). Each reference is the measured joint angle
        plus that correction, clipped to the joint range less ``yaw_limit_margin``.
        """
        task = self.wbc.leg_yaw
        if task is None or not task.active:
            return
        q = self.cache.q
        base_yaw = yaw_of(self.cache.rotation(self._base))
        targets, weights = self._yaw_targets, self._yaw_weights
        for k, (foot, (_, sign)) in enumerate(self.wbc.leg_yaw_joints.items()):
            if foot == stance.value:
                delta = wrap_angle(base_yaw - base_heading)
                weights[k] = self.config.stance_yaw_weight
            else:
                delta = wrap_angle(swing_heading - self._foot_yaw(foot))
                weights[k] = self.config.swing_yaw_weight
            targets[k] = q[task.iq[k]] + sign * delta
        np.maximum(targets, self._yaw_lo, out=targets)  # np.clip, as two ufuncs (the same figures)
        np.minimum(targets, self._yaw_hi, out=targets)
        self.wbc.set_leg_yaw(targets, weights)


class WalkingController(StepCycle):
    """Walking controller of a biped (two feet named ``left`` and ``right`` in the model).

    Args:
        robot: the robot model (controller side).
        config: gait and controller options.
    """

    def __init__(self, robot: RobotModel, config: WalkingConfig | None = None) -> None:
        if set(robot.feet) != set(LEGS):
            raise ValueError(f"walking needs feet 'left' and 'right', the model has {sorted(robot.feet)}")
        super().__init__(robot, config or WalkingConfig(), BipedGeometry)
