"""Either filter on a robot: the IMU mount and leg kinematics of a :class:`robots.RobotModel`
turn one tick of sensor readings into a base state in Pinocchio's conventions.

Per tick (:meth:`RobotEstimator.update`): propagate with the IMU reading (it covers the tick
that just ended), then for each foot the leg kinematics ``s_j`` (its ``<foot>-sole`` frame in the
IMU frame, from the encoder angles: ``s_j = fk_j(joint_q) - r`` with ``r`` the IMU position in the
base frame, axes shared), contacts added/removed from the contact flags, and the kinematic
correction. Output: the base pose from the IMU pose (``R_b = R``, ``p_b = p - R r``), the base
velocity ``v_b = R^T v - w x r`` (base frame) with ``w = gyro - b_g``, and the encoders'
joint angles and rates.

The filter starts at a given state (the robot's pose when it is switched on, e.g. the true state
of a simulation at t = 0) with the initial covariance of its noise model.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from robots.sensors import SensorSpec, sensor_spec
from robots.spatial import matrix_to_quat_wxyz, quat_to_matrix

from . import kernels
from .inekf import ContactInEKF, InEKFNoise
from .kf import ContactKF, KFNoise

METHODS = ("kf", "inekf")


def noise_for(spec: SensorSpec, kinematics: float = 0.01, contact: float = 0.005) -> InEKFNoise:
    """The InEKF noise model of a robot's sensors: its IMU class's densities and bias figures, plus
    the leg-kinematics std (m) and foot slip density (m/s/sqrt(Hz)) of the estimator's tuning."""
    imu = spec.imu
    return InEKFNoise(gyro=imu.gyro_noise, accel=imu.accel_noise, gyro_bias=imu.gyro_bias_walk,
                      accel_bias=imu.accel_bias_walk, contact=contact, kinematics=kinematics,
                      init_gyro_bias=imu.gyro_bias_init, init_accel_bias=imu.accel_bias_init)


class RobotEstimator:
    """Base state of ``robot`` from its sensors.

    Args:
        robot: :class:`robots.RobotModel` (the controller's nominal model).
        method: ``"inekf"`` or ``"kf"``.
        dt: control period, s.
        spec: the robot's :class:`robots.sensors.SensorSpec` (default: its table entry).
        noise: an :class:`InEKFNoise` / :class:`KFNoise` (default: from ``spec``).
    """

    def __init__(self, robot, method: str = "inekf", dt: float = 0.001, spec: SensorSpec | None = None,
                 noise=None, compiled: bool | None = None) -> None:
        if method not in METHODS:
            raise ValueError(f"estimator method must be one of {', '.join(METHODS)}, got {method!r}")
        self.robot = robot
        self.method = method
        self.dt = float(dt)
        self.spec = spec or sensor_spec(robot)
        self.r = np.array(self.spec.imu_position, dtype=float)
        self.feet = tuple(robot.feet)
        k = len(self.feet)
        if method == "inekf":
            self.filter = ContactInEKF(k, noise or noise_for(self.spec), compiled=compiled)
        else:
            self.filter = ContactKF(k, noise or KFNoise())
        self._compiled = bool(getattr(self.filter, "compiled", False))
        self._legs_model(robot.model)
        self.nq, self.nv = int(robot.model.nq), int(robot.model.nv)
        self.feet_body = np.zeros((k, 3))
        self.t = None
        self._gyro = np.zeros(3)
        if self._compiled:  # compile (or load from the cache) the output kernel now, not at the first tick
            kernels.base_state(self.filter._R, self.filter._cols, self.filter._b, self.r, self._gyro,
                               np.zeros(self.nq - 7), np.zeros(self.nv - 6), np.empty(self.nq), np.empty(self.nv))

    def _legs_model(self, model) -> None:
        """The leg kinematics on a reduced copy of the model: only the joints that carry a foot's
        sole frame, the floating base and every other joint locked at neutral (they do not move
        the soles in the base frame), so a tick's forward kinematics visits the legs only."""
        frames = [model.getFrameId(f"{f}-sole") for f in self.feet]
        keep = set()
        for fid in frames:
            keep |= set(int(j) for j in model.supports[model.frames[fid].parentJoint])
        keep.discard(0)
        keep.discard(1)  # the root joint (the floating base, at identity)
        lock = [j for j in range(1, model.njoints) if j not in keep]
        self._legs = pin.buildReducedModel(model, lock, pin.neutral(model))
        self._legs_data = self._legs.createData()
        self._legs_frames = [self._legs.getFrameId(f"{f}-sole") for f in self.feet]
        # reduced q from the encoders' joint_q (nq - 7,): the kept joints' coordinates
        take = []
        for j in sorted(keep):
            iq, nqj = int(model.idx_qs[j]), int(model.nqs[j])
            take += range(iq - 7, iq - 7 + nqj)
        self._legs_take = np.array(take, dtype=np.intp)
        self._legs_q = pin.neutral(self._legs)
        if self._legs_q.size != len(take):
            raise RuntimeError(f"reduced leg model has nq {self._legs_q.size}, expected {len(take)}")

    def leg_kinematics(self, joint_q: np.ndarray) -> np.ndarray:
        """(K, 3) each foot's sole point in the IMU frame at the joint angles (nq - 7,)."""
        q = self._legs_q
        np.asarray(joint_q).take(self._legs_take, out=q)
        model, data = self._legs, self._legs_data
        pin.forwardKinematics(model, data, q)
        out = self.feet_body
        for j, fid in enumerate(self._legs_frames):
            out[j] = pin.updateFramePlacement(model, data, fid).translation
        out -= self.r
        return out

    def reset(self, q: np.ndarray, v: np.ndarray, reading=None) -> None:
        """Start at the base state (q (nq,), v (nv,)); with ``reading``, also take its contacts."""
        rot = quat_to_matrix(q[3:7])
        w = v[3:6]
        p_imu = q[:3] + rot @ self.r
        v_imu = rot @ (v[:3] + np.cross(w, self.r))
        self.filter.initialize(rot, v_imu, p_imu)
        self.t = None
        if reading is not None:
            feet = self.leg_kinematics(reading.joint_q)
            self.filter.step(reading.gyro, reading.accel, 0.0, reading.contact, feet)
            self.t = reading.t
            self._gyro = np.asarray(reading.gyro, dtype=float)

    def update(self, reading) -> tuple[np.ndarray, np.ndarray]:
        """One tick: ``reading`` has ``t``, ``gyro``, ``accel`` (3,), ``joint_q`` (nq - 7,),
        ``joint_v`` (nv - 6,) and ``contact`` (K,) (a :class:`backends.sensors.SensorReading`).
        Returns the estimated ``(q (nq,), v (nv,))`` (new arrays)."""
        gyro = np.ascontiguousarray(reading.gyro, dtype=float)
        dt = reading.t - self.t if self.t is not None and reading.t > self.t else 0.0
        self.t = reading.t
        feet = self.leg_kinematics(reading.joint_q)
        self.filter.step(gyro, reading.accel, dt, reading.contact, feet)
        self._gyro = gyro
        return self.state(reading)

    def state(self, reading) -> tuple[np.ndarray, np.ndarray]:
        """The estimate as Pinocchio ``(q, v)`` with the reading's joints (new arrays)."""
        f = self.filter
        if self._compiled:
            q, v = np.empty(self.nq), np.empty(self.nv)
            c = np.ascontiguousarray
            kernels.base_state(f._R, f._cols, f._b, self.r, self._gyro, c(reading.joint_q, dtype=float),
                               c(reading.joint_v, dtype=float), q, v)
            return q, v
        rot = f.R
        w = self._gyro - f.bg
        q = np.empty(self.nq)
        v = np.empty(self.nv)
        q[:3] = f.p - rot @ self.r
        qw, qx, qy, qz = matrix_to_quat_wxyz(rot)
        q[3:7] = (qx, qy, qz, qw)
        q[7:] = reading.joint_q
        v[:3] = rot.T @ f.v - np.cross(w, self.r)
        v[3:6] = w
        v[6:] = reading.joint_v
        return q, v
