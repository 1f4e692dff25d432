"""The simple baseline: an attitude filter for the orientation and a linear Kalman filter on the
base position, velocity and footholds (the structure of the linear contact filters used on
Cassie-class bipeds; our own code).

The orientation comes from the IMU alone (:class:`AttitudeFilter`); given it, the rest is linear:
the accelerometer, rotated into the world, drives position and velocity, and each foot in contact
is a fixed world point observed by leg kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.spatial import so3_exp

from .inekf import GRAVITY


@dataclass(frozen=True)
class KFNoise:
    """Noise model of the linear filter.

    Attributes:
        accel: accelerometer white noise density, m/s^2/sqrt(Hz) (inflated for the orientation error).
        contact: foot slip velocity noise, m/s/sqrt(Hz).
        kinematics: std of a foot position from leg kinematics, m.
        init_velocity, init_position: initial std, m/s, m.
        tilt_gain: proportional gain of the attitude filter on the accelerometer's tilt error, 1/s.
        bias_gain: integral gain (gyro bias), 1/s^2.
    """

    accel: float = 0.1
    contact: float = 0.05
    kinematics: float = 0.005
    init_velocity: float = 0.05
    init_position: float = 0.001
    tilt_gain: float = 1.0
    bias_gain: float = 0.01

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"KFNoise.{name} must be a finite number > 0, got {value!r}")


class AttitudeFilter:
    """Complementary (Mahony-type) attitude filter: integrates the gyro and pulls the estimated
    gravity direction towards the accelerometer's.

    With ``u = R^T e_z`` the estimated up direction in the IMU frame and ``f = accel / |accel|``
    the measured one (at rest the specific force points up), the tilt error is ``e = f x u`` and::

        w = gyro - b + k_p e,   R+ = R Exp(w dt),   b+ = b - k_i e dt

    Yaw is not observed (it drifts with the gyro bias left in ``b``).
    """

    def __init__(self, tilt_gain: float = 1.0, bias_gain: float = 0.01) -> None:
        self.kp = float(tilt_gain)
        self.ki = float(bias_gain)
        self.R = np.eye(3)
        self.bias = np.zeros(3)

    def initialize(self, rot: np.ndarray, gyro_bias: np.ndarray | None = None) -> None:
        self.R = np.array(rot, dtype=float)
        self.bias = np.zeros(3) if gyro_bias is None else np.array(gyro_bias, dtype=float)

    def update(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> None:
        norm = float(np.linalg.norm(accel))
        e = np.zeros(3)
        if norm > 1e-6:
            e = np.cross(accel / norm, self.R[2])  # R^T e_z is the third row of R
        w = gyro - self.bias + self.kp * e
        self.bias = self.bias - self.ki * e * dt
        self.R = self.R @ so3_exp(w * dt)


class ContactKF:
    """Linear Kalman filter on ``x = [p, v, d_1 .. d_K]`` (6 + 3K,), world frame, given the
    orientation R.

    Process (input ``u = R accel + g``, the world acceleration)::

        p+ = p + v dt + u dt^2 / 2,   v+ = v + u dt,   d_j+ = d_j (+ slip noise)
        F = [[I, I dt, 0], [0, I, 0], [0, 0, I]],   Q = diag(s_a^2 dt^3/3 .., s_a^2 dt I, s_d^2 dt I)
        (with the p-v cross terms s_a^2 dt^2 / 2 of a white acceleration)

    Measurement of a foot in contact (``s_j`` the foot in the IMU frame): ``R s_j = d_j - p + n``,
    ``H_j = [-I, 0, .., I (at d_j), ..]``, ``N_j = s_kin^2 I``. A touchdown adds ``d_j = p + R s_j``
    with the covariance rows of p (plus ``s_kin^2 I``); a lift-off zeroes the slot.

    Args:
        n_feet: K.
        noise: :class:`KFNoise`.
    """

    def __init__(self, n_feet: int, noise: KFNoise | None = None, gravity: np.ndarray = GRAVITY) -> None:
        if int(n_feet) < 1:
            raise ValueError(f"n_feet must be >= 1, got {n_feet!r}")
        self.n_feet = int(n_feet)
        self.noise = noise or KFNoise()
        self.gravity = np.asarray(gravity, dtype=float).copy()
        self.n = 6 + 3 * self.n_feet
        self.attitude = AttitudeFilter(self.noise.tilt_gain, self.noise.bias_gain)
        self.initialize(np.eye(3), np.zeros(3), np.zeros(3))

    def initialize(self, rot: np.ndarray, v: np.ndarray, p: np.ndarray) -> None:
        self.attitude.initialize(rot)
        self.x = np.zeros(self.n)
        self.x[0:3] = p
        self.x[3:6] = v
        self.contact = np.zeros(self.n_feet, dtype=bool)
        self.P = np.zeros((self.n, self.n))
        self.P[0:3, 0:3] = self.noise.init_position ** 2 * np.eye(3)
        self.P[3:6, 3:6] = self.noise.init_velocity ** 2 * np.eye(3)

    @property
    def R(self) -> np.ndarray:
        return self.attitude.R

    @property
    def p(self) -> np.ndarray:
        return self.x[0:3]

    @property
    def v(self) -> np.ndarray:
        return self.x[3:6]

    @property
    def bg(self) -> np.ndarray:
        return self.attitude.bias

    def step(self, gyro: np.ndarray, accel: np.ndarray, dt: float, contact: np.ndarray,
             feet_body: np.ndarray) -> None:
        """One tick: :meth:`propagate` over dt (none for dt <= 0), :meth:`set_contacts`, :meth:`correct`."""
        if dt > 0:
            self.propagate(gyro, accel, dt)
        self.set_contacts(contact, feet_body)
        self.correct(feet_body)

    def propagate(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> None:
        """Attitude update, then the linear prediction (see the class docstring)."""
        rot = self.attitude.R
        u = rot @ accel + self.gravity
        x = self.x
        x[0:3] += x[3:6] * dt + 0.5 * dt * dt * u
        x[3:6] += u * dt
        P = self.P
        # F P F^T with F = I + E dt, E the p <- v block: only the p rows/columns change
        P[0:3, :] += dt * P[3:6, :]
        P[:, 0:3] += dt * P[:, 3:6]
        sa2 = self.noise.accel ** 2
        P[0:3, 0:3] += sa2 * dt ** 3 / 3.0 * np.eye(3)
        P[0:3, 3:6] += sa2 * dt ** 2 / 2.0 * np.eye(3)
        P[3:6, 0:3] += sa2 * dt ** 2 / 2.0 * np.eye(3)
        P[3:6, 3:6] += sa2 * dt * np.eye(3)
        sd2 = self.noise.contact ** 2 * dt
        for j in np.flatnonzero(self.contact):
            s = 6 + 3 * j
            P[s:s + 3, s:s + 3] += sd2 * np.eye(3)
        self.attitude.update(gyro, accel, dt)

    def set_contacts(self, contact: np.ndarray, feet_body: np.ndarray) -> None:
        """Touchdowns and lift-offs (see the class docstring); feet_body (K, 3) in the IMU frame."""
        contact = np.asarray(contact, dtype=bool)
        if contact.shape != (self.n_feet,):
            raise ValueError(f"contact must have shape ({self.n_feet},), got {contact.shape}")
        P = self.P
        for j in range(self.n_feet):
            s = 6 + 3 * j
            if self.contact[j] and not contact[j]:
                P[s:s + 3, :] = 0.0
                P[:, s:s + 3] = 0.0
                self.x[s:s + 3] = 0.0
            elif contact[j] and not self.contact[j]:
                self.x[s:s + 3] = self.x[0:3] + self.R @ feet_body[j]
                P[s:s + 3, :] = P[0:3, :]
                P[:, s:s + 3] = P[:, 0:3]
                P[s:s + 3, s:s + 3] = P[0:3, 0:3] + self.noise.kinematics ** 2 * np.eye(3)
        self.contact = contact.copy()

    def correct(self, feet_body: np.ndarray) -> None:
        """Leg-kinematics update of the feet in contact (see the class docstring)."""
        feet = np.flatnonzero(self.contact)
        m = len(feet)
        if m == 0:
            return
        z = np.empty(3 * m)
        H = np.zeros((3 * m, self.n))
        rot = self.R
        for r, j in enumerate(feet):
            s = 6 + 3 * j
            z[3 * r:3 * r + 3] = rot @ feet_body[j] - (self.x[s:s + 3] - self.x[0:3])
            H[3 * r:3 * r + 3, 0:3] = -np.eye(3)
            H[3 * r:3 * r + 3, s:s + 3] = np.eye(3)
        ph = self.P @ H.T
        S = H @ ph
        S[np.diag_indices(3 * m)] += self.noise.kinematics ** 2
        gain = np.linalg.solve(S, ph.T).T
        self.x = self.x + gain @ z
        self.P = self.P - gain @ ph.T
        self.P = 0.5 * (self.P + self.P.T)

