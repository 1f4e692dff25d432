"""The engine-neutral simulator interface: :class:`Backend`, :class:`State`, :class:`Contact`.

Conventions (Pinocchio's, free-flyer root, see :mod:`robots.model`):

* ``q`` (nq,) = ``[x y z qx qy qz qw, joints in Pinocchio order]``: position and orientation of
  the pelvis (base) frame in the world;
* ``v`` (nv,) = ``[v_lin, v_ang, joint rates]``: linear velocity of the pelvis frame origin and
  angular velocity, both expressed in the pelvis (local) frame;
* torques ``tau`` (nu,) are joint-side torques in ``robot.actuated_joints`` order;
* forces are in the world frame, N; the world z axis points up (gravity along -z).

A backend owns one engine instance. Everything the paper perturbs is one call:
:meth:`Backend.set_external_force` (push on the pelvis), :meth:`Backend.set_velocity_bias`
(biased velocity estimate), ``slope`` in :func:`backends.make` (sloped floor), and the
robot variant passed in (payload, scaled leg masses).
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from robots.spatial import matrix_to_quat, quat_to_matrix, tilt_matrix
from robots.validation import check_vector

from . import disturbances
from .disturbances import ForceProfile, as_vector3

log = logging.getLogger(__name__)

#: Slack when checking that control_dt is a whole number of sim_dt.
_DT_REL_TOL = 1e-9


@dataclass(frozen=True)
class SimConfig:
    """Engine-independent simulation settings (validated on construction).

    Attributes:
        control_dt: period of :meth:`Backend.step`, s; a whole multiple of ``sim_dt``.
        sim_dt: physics time step, s.
        gravity: gravity on (-9.81 m/s^2 along world z) or off.
        slope: floor inclination, rad, a rotation about the world ``slope_axis`` through the origin.
        slope_axis: ``"x"`` or ``"y"``.
        friction: sliding friction coefficient of the robot-floor contacts.
        fixed_base: weld the pelvis to the world at the pose given to :meth:`Backend.reset`.
    """

    control_dt: float = 0.001
    sim_dt: float = 0.0005
    gravity: bool = True
    slope: float = 0.0
    slope_axis: str = "y"
    friction: float = 1.0
    fixed_base: bool = False

    def __post_init__(self) -> None:
        for name in ("control_dt", "sim_dt", "slope", "friction"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise ValueError(f"{name} must be a number, got {value!r}")
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if self.sim_dt <= 0:
            raise ValueError(f"sim_dt must be > 0 s, got {self.sim_dt}")
        if self.control_dt <= 0:
            raise ValueError(f"control_dt must be > 0 s, got {self.control_dt}")
        ratio = self.control_dt / self.sim_dt
        if round(ratio) < 1 or abs(ratio - round(ratio)) > _DT_REL_TOL * max(1.0, ratio):
            raise ValueError(f"control_dt ({self.control_dt} s) must be a whole multiple of sim_dt ({self.sim_dt} s)")
        if self.slope_axis not in ("x", "y"):
            raise ValueError(f"slope_axis must be 'x' or 'y', got {self.slope_axis!r}")
        if abs(self.slope) >= np.pi / 2:
            raise ValueError(f"slope must be within (-pi/2, pi/2) rad, got {self.slope}")
        if self.friction <= 0:
            raise ValueError(f"friction must be > 0, got {self.friction}")
        for name in ("gravity", "fixed_base"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.control_dt / self.sim_dt))

    @property
    def gravity_vector(self) -> np.ndarray:
        """(3,) world gravity, m/s^2."""
        return np.array([0.0, 0.0, -9.81 if self.gravity else 0.0])

    @property
    def floor_quat_xyzw(self) -> np.ndarray:
        """(4,) orientation of the floor, ``[x y z w]``."""
        axis = np.array([1.0, 0.0, 0.0]) if self.slope_axis == "x" else np.array([0.0, 1.0, 0.0])
        return np.concatenate([np.sin(self.slope / 2) * axis, [np.cos(self.slope / 2)]])

    @property
    def floor_normal(self) -> np.ndarray:
        """(3,) unit upward normal of the floor in the world frame."""
        return quat_to_matrix(self.floor_quat_xyzw)[:, 2]

    def floor_height(self, x: float, y: float) -> float:
        """Height (m) of the floor plane (through the origin) at the world point ``(x, y)``."""
        n = self.__dict__.get("_normal")
        if n is None:  # (a fall check asks every tick: the normal once, as floats)
            n = self.floor_normal.tolist()
            object.__setattr__(self, "_normal", n)
        return float(-(n[0] * x + n[1] * y) / n[2])


@dataclass
class State:
    """A robot state in Pinocchio conventions (see the module docstring).

    Attributes:
        t: simulation time since the last reset, s.
        q: (nq,) configuration ``[x y z qx qy qz qw, joints]``.
        v: (nv,) velocity ``[v_lin (local), v_ang (local), joint rates]``.
    """

    t: float
    q: np.ndarray
    v: np.ndarray

    def copy(self) -> "State":
        return State(self.t, self.q.copy(), self.v.copy())


@dataclass
class Contact:
    """Floor contact of one robot contact point (e.g. ``"left-toe"``).

    Attributes:
        active: the engine reports a contact carrying a positive normal force.
        normal_force: force along the contact normal, N (>= 0).
        force: (3,) total contact force (normal + friction) on the robot, world frame, N.
        normal: (3,) unit contact normal (pointing from the floor into the robot), world
            frame; zeros when inactive.
    """

    active: bool = False
    normal_force: float = 0.0
    force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    normal: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class FloorContact:
    """One robot-floor contact as the engine reports it (feet and body shells alike).

    Attributes:
        body: robot body (link) name touching the floor.
        point: robot contact-point name (e.g. ``"left-toe"``) or None for a body shell.
        position: (3,) contact position, world frame, m.
        normal: (3,) unit normal from the floor into the robot, world frame.
        normal_force: N (>= 0).
        force: (3,) force on the robot (normal + friction), world frame, N.
    """

    body: str
    point: str | None
    position: np.ndarray
    normal: np.ndarray
    normal_force: float
    force: np.ndarray


class Backend(ABC):
    """One simulated robot in one physics engine, stepped at ``control_dt``.

    Subclasses implement the engine hooks (``_engine_*``); this class owns time, torque
    checks and saturation, the disturbances and the biased measurement.

    Args:
        robot: a :class:`robots.RobotModel` (its variant carries payload and leg masses).
        config: validated :class:`SimConfig`.
    """

    #: engine name accepted by :func:`backends.make`
    name: str = ""

    def __init__(self, robot, config: SimConfig) -> None:
        self.robot = robot
        self.config = config
        self.nq = int(robot.model.nq)
        self.nv = int(robot.model.nv)
        self.nu = int(robot.nu)
        self.torque_limit = np.asarray(robot.torque_limit, dtype=float).copy()
        self.contact_names = [c.name for c in robot.contacts]
        self._substeps = config.substeps
        self._n_sim_steps = 0
        self._force_profile: ForceProfile | None = None
        self._velocity_bias = np.zeros(3)
        self._velocity_bias_on = False  # any(_velocity_bias), kept by set_velocity_bias
        self._applied_torque = np.zeros(self.nu)
        self._applied_force = np.zeros(3)
        self._saturated = np.zeros(self.nu, dtype=bool)
        self._saturation_count = 0
        self._closed = False
        self._com_data = None  # Pinocchio data of com() (made on first use)
        # the engine's state is read once per physics step: (resets, sim steps) of the cached read
        self._n_resets = 0
        self._state_key: tuple[int, int] | None = None
        self._state_qv: tuple[np.ndarray, np.ndarray] | None = None
        self._no_force = np.zeros(3)
        self._no_force.flags.writeable = False
        # plant error on actuation and measurement (a randomized plant, see robots.randomize)
        plant = getattr(robot, "plant", None)
        self.plant = plant
        self._strength = np.ones(self.nu) if plant is None else plant.motor_strength_array(self.nu)
        self._strength_flag = bool(np.any(self._strength != 1.0))  # x * 1.0 == x: skipped when all ones
        self._latency = 0 if plant is None else int(plant.latency_ticks)
        self._torque_queue: deque = deque()
        self._noise_seed = None if plant is None else [int(plant.seed), 1001]
        self._noise_rng = np.random.default_rng(self._noise_seed)
        self._q_noise = 0.0 if plant is None else float(plant.q_noise)
        self._v_noise = 0.0 if plant is None else float(plant.v_noise)
        self._imu_rot = None
        self._gyro_bias = np.zeros(3)
        self._sensors = None  # a backends.sensors.SensorSuite once enable_sensors is called
        if plant is not None and (any(plant.imu_tilt) or any(plant.gyro_bias)):
            roll, pitch = plant.imu_tilt
            self._imu_rot = tilt_matrix(roll, pitch)  # Ry(pitch) Rx(roll)
            self._gyro_bias = np.asarray(plant.gyro_bias, dtype=float)

    # ------------------------------------------------------------------ properties
    @property
    def control_dt(self) -> float:
        return self.config.control_dt

    @property
    def sim_dt(self) -> float:
        return self.config.sim_dt

    @property
    def time(self) -> float:
        """Simulation time since the last reset, s (an integer number of ``sim_dt``)."""
        return self._n_sim_steps * self.config.sim_dt

    @property
    def applied_torque(self) -> np.ndarray:
        """(nu,) joint torques actually applied in the last step (after saturation, and after the
        plant's latency and motor strength when the robot is a randomized plant), N m."""
        return self._applied_torque.copy()

    @property
    def saturated(self) -> np.ndarray:
        """(nu,) bool: which torques were clipped in the last step."""
        return self._saturated.copy()

    @property
    def saturation_count(self) -> int:
        """Number of torque entries clipped at ``torque_limit`` since the last reset."""
        return self._saturation_count

    @property
    def applied_external_force(self) -> np.ndarray:
        """(3,) world-frame force applied on the pelvis during the last substep, N."""
        return self._applied_force.copy()

    @property
    def velocity_bias(self) -> np.ndarray:
        """(3,) world-frame bias added to the measured base linear velocity, m/s."""
        return self._velocity_bias.copy()

    # ------------------------------------------------------------------ main API
    def reset(self, q: np.ndarray | None = None, v: np.ndarray | None = None) -> None:
        """Put the robot at configuration q (nq,) (default ``robot.q_stand``) with velocity v (nv,) (default 0).

        Also sets time to 0 (the clock of force profiles), the applied torques to 0 and
        the saturation count to 0. The disturbances stay set. With ``fixed_base`` the
        pelvis is welded at ``q[:7]`` and the base part of v must be zero.
        """
        self._check_open()
        q = self.robot.q_stand.copy() if q is None else check_vector(q, self.nq, "q")
        v = np.zeros(self.nv) if v is None else check_vector(v, self.nv, "v")
        norm = np.linalg.norm(q[3:7])
        if abs(norm - 1.0) > 1e-6:
            raise ValueError(f"q[3:7] must be a unit quaternion (x y z w), got norm {norm:.6g}")
        q[3:7] /= norm
        if self.config.fixed_base and np.any(v[:6] != 0.0):
            raise ValueError(f"fixed_base: the base velocity v[:6] must be zero, got {v[:6]}")
        self._n_sim_steps = 0
        self._n_resets += 1
        self._state_key = None
        self._applied_torque = np.zeros(self.nu)
        self._applied_force = np.zeros(3)
        self._saturated = np.zeros(self.nu, dtype=bool)
        self._saturation_count = 0
        self._torque_queue = deque(np.zeros(self.nu) for _ in range(self._latency))
        self._noise_rng = np.random.default_rng(self._noise_seed)
        self._engine_reset(q, v)
        self._state_key = None  # (a read during the engine's reset is not the state it left)
        if getattr(self, "_sensors", None) is not None:
            self._sensors.reset(self.state(), self.contacts())
        log.debug("%s: reset at base %s", self.name, q[:3])

    def step(self, tau: np.ndarray) -> None:
        """Apply joint torques tau (nu,) N m (``robot.actuated_joints`` order) for one control period.

        Torques are clipped at ``±robot.torque_limit`` (see :attr:`saturation_count`); a
        randomized plant then delays them by its latency (control ticks) and scales them by its
        motor strengths; the engine advances ``control_dt / sim_dt`` substeps with the result
        held constant.
        """
        self._check_open()
        tau = self._check_torque(tau)
        lim = self.torque_limit
        clipped = np.minimum(tau, lim)
        np.maximum(clipped, -lim, out=clipped)
        self._saturated = clipped != tau
        n_sat = int(np.count_nonzero(self._saturated))
        if n_sat:
            self._saturation_count += n_sat
            log.debug("%s t=%.4f: %d torque(s) saturated", self.name, self.time, n_sat)
        if self._latency:
            self._torque_queue.append(clipped)
            clipped = self._torque_queue.popleft()
        if self._strength_flag:
            clipped = clipped * self._strength
        self._applied_torque = clipped
        self._state_key = None
        for _ in range(self._substeps):
            force = self._current_force(self.time)
            self._applied_force = force
            self._engine_substep(clipped, force)
            self._n_sim_steps += 1
        sensors = getattr(self, "_sensors", None)
        if sensors is not None:
            sensors.sample(self.state(), self.contacts())

    def state(self) -> State:
        """The true state (Pinocchio conventions), as a fresh :class:`State` (fresh arrays).

        The engine is read once per physics step: the true state after a tick's step and the
        next tick's measured state come from one ``_engine_state`` call.
        """
        self._check_open()
        q = self._true_q()
        return State(self.time, q.copy(), self._state_qv[1].copy())

    def _true_q(self) -> np.ndarray:
        """(nq,) the true configuration, from the once-per-step engine read (not a copy: read only)."""
        key = (self._n_resets, self._n_sim_steps)
        if self._state_key != key:
            self._state_qv = self._engine_state()
            self._state_key = key
        return self._state_qv[0]

    def set_sensor_noise(self, q_std: float, v_std: float, seed: int) -> None:
        """White Gaussian noise on what :meth:`measured_state` reports: std ``q_std`` on every
        coordinate of q (rad, m; the quaternion kept unit) and ``v_std`` on v (rad/s, m/s),
        drawn from ``seed`` (the stream restarts at every :meth:`reset`). Replaces a randomized
        plant's own levels; (0, 0) switches the noise off."""
        for name, value in (("q_std", q_std), ("v_std", v_std)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"set_sensor_noise: {name} must be a finite number >= 0, got {value!r}")
        if not 0 <= int(seed) < 2**32:
            raise ValueError(f"set_sensor_noise: seed must be in [0, 2**32), got {seed!r}")
        self._q_noise, self._v_noise = float(q_std), float(v_std)
        self._noise_seed = [int(seed), 1002]
        self._noise_rng = np.random.default_rng(self._noise_seed)

    def com(self) -> np.ndarray:
        """(3,) the plant's centre of mass in the world (m), from the simulated model itself
        (masses and geometry the controller may not know), at the current true state.

        The default computes it with Pinocchio on the plant's own description; an engine whose
        plant is not that description (a user's model file) overrides it with the engine's."""
        self._check_open()
        import pinocchio as pin

        q = self._true_q()
        if self._com_data is None:
            self._com_data = self.robot.model.createData()
        return np.array(pin.centerOfMass(self.robot.model, self._com_data, q), dtype=float)

    def measured_state(self) -> State:
        """The state the robot's sensors would report: :meth:`state` with the velocity bias and,
        for a randomized plant, its IMU bias and sensor noise.

        The world-frame bias b (3,) is added to the pelvis linear velocity, so
        ``R @ v_lin_measured = R @ v_lin_true + b`` with R the pelvis orientation. A plant's
        IMU bias tilts the measured pelvis orientation (roll, pitch in the world) and adds a
        gyro bias to the angular velocity; its noise is white Gaussian on every coordinate of
        q (std ``q_noise``, the quaternion left unit) and v (std ``v_noise``), drawn from a
        stream seeded by the plant seed (the same at every reset).
        """
        s = self.state()
        if self._velocity_bias_on:
            rot = quat_to_matrix(s.q[3:7])
            s.v[:3] += rot.T @ self._velocity_bias
        if self._imu_rot is not None:
            rot = self._imu_rot @ quat_to_matrix(s.q[3:7])
            s.q[3:7] = matrix_to_quat(rot, s.q[3:7])
            s.v[3:6] += self._gyro_bias
        if self._q_noise:
            noise = self._noise_rng.normal(0.0, self._q_noise, self.nq)
            noise[3:7] = 0.0
            s.q += noise
        if self._v_noise:
            s.v += self._noise_rng.normal(0.0, self._v_noise, self.nv)
        return s

    def enable_sensors(self, seed: int = 0, spec=None) -> None:
        """Sample what the robot measures (:mod:`backends.sensors`: encoders, IMU, foot contact)
        at the end of every :meth:`step`, from ``seed`` (restarting at every :meth:`reset`);
        ``spec`` a :class:`robots.sensors.SensorSpec` (default: the robot's)."""
        from .sensors import SensorSuite

        self._sensors = SensorSuite(self.robot, self.control_dt, self.config.gravity_vector, seed, spec)
        self._sensors.reset(self.state(), self.contacts())

    def sensors(self):
        """The :class:`backends.sensors.SensorReading` of the last step (after :meth:`enable_sensors`)."""
        if self._sensors is None:
            raise RuntimeError(f"{self.name}: sensors() needs enable_sensors() first")
        return self._sensors.reading

    def contacts(self) -> dict[str, Contact]:
        """Floor contact of each robot contact point, by name (``robot.contacts`` order).

        Figures are those of the last physics substep; several engine contacts on one
        point are summed.
        """
        out = {name: Contact() for name in self.contact_names}
        for fc in self.floor_contacts():
            if fc.point is None:
                continue
            c = out[fc.point]
            c.normal_force += fc.normal_force
            c.force = c.force + fc.force
            if fc.normal_force > 0.0:
                c.normal = fc.normal.copy()
        for c in out.values():
            c.active = c.normal_force > 0.0
        return out

    def foot_normal_forces(self, feet: dict) -> dict[str, float]:
        """Foot -> the sum of the normal forces (N) on its contact points, for ``feet`` (foot ->
        contact point names): ``sum(contacts()[c].normal_force for c in points)`` per foot, the
        figures of the last physics substep."""
        contacts = self.contacts()
        return {f: sum(contacts[c].normal_force for c in names) for f, names in feet.items()}

    def floor_contacts(self) -> list[FloorContact]:
        """Every robot-floor contact of the last physics substep (feet and body shells)."""
        self._check_open()
        return self._engine_floor_contacts()

    def total_normal_force(self) -> float:
        """Sum of the normal forces of all robot-floor contacts (feet and body shells), N."""
        return float(sum(fc.normal_force for fc in self.floor_contacts()))

    def total_contact_force(self) -> np.ndarray:
        """(3,) sum of all robot-floor contact forces on the robot (normal + friction), world frame, N."""
        total = np.zeros(3)
        for fc in self.floor_contacts():
            total += fc.force
        return total

    # ------------------------------------------------------------------ disturbances
    def set_external_force(self, force) -> None:
        """Apply a world-frame force on the pelvis, at the pelvis centre of mass.

        Args:
            force: None (remove), a constant (3,) N, or a callable ``t -> (3,)`` evaluated at
                the start of every substep with ``t`` the backend time (s since reset),
                e.g. :func:`backends.ramp`.
        """
        profile = disturbances.as_profile(force)
        if profile is not None and not isinstance(profile, disturbances.Constant):
            as_vector3(profile(self.time), "external force profile value")  # fail now, not mid-run
        self._force_profile = profile

    def set_velocity_bias(self, bias) -> None:
        """Bias (3,) m/s, world frame, added to the base linear velocity of :meth:`measured_state` (None: 0)."""
        self._velocity_bias = np.zeros(3) if bias is None else as_vector3(bias, "velocity bias")
        self._velocity_bias_on = bool(np.any(self._velocity_bias))

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        """Release the engine (idempotent)."""
        if not self._closed:
            self._engine_close()
            self._closed = True

    def __enter__(self) -> "Backend":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: engine modules may be gone
            pass

    def __repr__(self) -> str:
        c = self.config
        return (f"{type(self).__name__}(robot={self.robot.name!r}, control_dt={c.control_dt}, sim_dt={c.sim_dt}, "
                f"gravity={c.gravity}, slope={c.slope}, slope_axis={c.slope_axis!r}, friction={c.friction}, "
                f"fixed_base={c.fixed_base})")

    # ------------------------------------------------------------------ helpers
    def _current_force(self, t: float) -> np.ndarray:
        if self._force_profile is None:
            return self._no_force  # read-only zeros
        return as_vector3(self._force_profile(t), f"external force at t={t:.6g} s")

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{self.name} backend is closed")

    def _check_torque(self, tau) -> np.ndarray:
        """tau as a fresh (nu,) float array; the full check (naming the fault) only when the
        cheap one fails: a float64 (nu,) array whose squared norm is finite."""
        if type(tau) is np.ndarray and tau.dtype == np.float64 and tau.shape == (self.nu,):
            s = float(tau @ tau)
            if s - s == 0.0:  # finite (an inf or NaN entry makes it NaN; |tau| > 1e154: full check)
                return tau.copy()
        return check_vector(tau, self.nu, "tau")


    # ------------------------------------------------------------------ engine hooks
    @abstractmethod
    def _engine_reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Set the engine to (q, v), clearing its warm starts and contact caches."""

    @abstractmethod
    def _engine_substep(self, tau: np.ndarray, force: np.ndarray) -> None:
        """Advance one ``sim_dt`` with joint torques tau (nu,) and pelvis force (3,)."""

    @abstractmethod
    def _engine_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Current (q (nq,), v (nv,)) in Pinocchio conventions."""

    @abstractmethod
    def _engine_floor_contacts(self) -> list[FloorContact]:
        """All robot-floor contacts of the last substep."""

    @abstractmethod
    def _engine_close(self) -> None:
        """Free the engine."""
