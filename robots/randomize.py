"""Randomized plants: robot variants that differ from the controller's model, drawn from a seed.

The controller is always built on the nominal model (``robots.load("cassie")``); a plant
drawn here is what the simulator runs instead (``robots.load("cassie", plant=draw)``).
Each factor of model error can be drawn alone or all together, and a factor's values do not
depend on which other factors are drawn (each factor has its own random stream, seeded by
``(seed, factor)``), so "mass alone" is exactly the mass part of "all".

>>> draw = draw_plant(7)                          # every factor, moderate ranges
>>> draw = draw_plant(7, factors=["mass"])       # masses and inertias only
>>> plant = robots.load("cassie", plant=draw)     # doctest: +SKIP

Factors (:data:`FACTORS`) and what they change:

=================  ==========================================================================
``mass``           every link's mass and rotational inertia by a factor in ``1 +- mass``
``com``            every link's centre of mass by up to ``+-com`` m per axis
``springs``        stiffness and damping of the leg springs, factors in ``1 +- springs``
``motors``         torque each motor actually delivers, factor in ``1 +- motors`` (unknown
                   to the controller, applied after saturation)
``joint_friction`` Coulomb friction ``U(0, joint_friction)`` N m on every actuated joint and
                   joint damping factors in ``1 +- joint_damping``
``contacts``       toe/heel points shifted in the sole plane by up to ``+-contact_shift`` m,
                   sole length (toe-heel distance) by a factor in ``1 +- sole_length``
``floor_friction`` floor friction coefficient in ``floor_friction`` (a range)
``loop_compliance`` loop-closure softness: MuJoCo ``solref`` time constant of the loop
                   equalities (log-uniform in ``loop_timeconst``), PyBullet constraint ERP
``contact_softness`` MuJoCo contact ``solref``/``solimp``, friction cone (elliptic or
                   pyramidal) and ``impratio``; PyBullet contact stiffness and damping
``self_collision`` leg-leg collisions on (probability ``self_collision``) or off
``sensor_noise``   white noise on the measured q and v (std up to ``q_noise``, ``v_noise``)
``latency``        torques applied 0 to ``latency`` control ticks late
``imu_bias``       base roll/pitch bias (up to ``+-imu_tilt`` rad) and gyro bias (``+-gyro``)
=================  ==========================================================================

Description-level factors (mass, com, springs, joint friction, contacts) go into the
generated engine files (:meth:`PlantDraw.apply`); engine-level ones (contact softness, loop
compliance, self collision) are emitted into the MJCF or applied by the PyBullet backend;
measurement and actuation factors (motors, sensor noise, latency, IMU bias) are applied by
every backend through :class:`backends.Backend`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from .description import ContactPoint, Inertial, RobotDescription

FACTORS = ("mass", "com", "springs", "motors", "joint_friction", "contacts", "floor_friction",
           "loop_compliance", "contact_softness", "self_collision", "sensor_noise", "latency", "imu_bias")


def _check_range(name: str, value, lo: float = 0.0, hi: float = math.inf) -> None:
    vals = value if isinstance(value, tuple) else (value,)
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
            raise ValueError(f"randomization range {name} must be finite numbers in [{lo}, {hi}], got {value!r}")
    if isinstance(value, tuple) and (len(value) != 2 or value[0] > value[1]):
        raise ValueError(f"randomization range {name} must be (low, high) with low <= high, got {value!r}")


@dataclass(frozen=True)
class RandomizationRanges:
    """How far a randomized plant may differ from the model (defaults: the "moderate" ranges).

    Relative ranges are half-widths (``0.2``: factors in [0.8, 1.2]); ``(low, high)`` pairs
    are absolute ranges. Every field is validated; :meth:`scaled` widens or narrows all.
    """

    mass: float = 0.20
    com: float = 0.02
    springs: float = 0.30
    motors: float = 0.15
    joint_friction: float = 0.5         # N m, upper bound of the Coulomb friction
    joint_damping: float = 0.5          # relative
    contact_shift: float = 0.015        # m
    sole_length: float = 0.15           # relative
    floor_friction: tuple[float, float] = (0.5, 1.2)
    loop_timeconst: tuple[float, float] = (0.002, 0.02)   # s; 0.002 is the nominal (stiff) loop
    contact_timeconst: tuple[float, float] = (0.005, 0.03)  # s; MuJoCo's default is 0.02
    contact_dampratio: tuple[float, float] = (0.7, 1.3)
    contact_solimp0: tuple[float, float] = (0.8, 0.95)     # MuJoCo solimp d0 (default 0.9)
    impratio: tuple[float, float] = (1.0, 10.0)
    pyramidal_probability: float = 0.5
    pybullet_contact_stiffness: tuple[float, float] = (3.0e4, 3.0e5)  # N/m, log-uniform
    self_collision: float = 0.5         # probability of leg-leg collisions being on
    q_noise: float = 0.002              # rad (joints), m (base position): std upper bound
    v_noise: float = 0.05               # rad/s, m/s: std upper bound
    latency: int = 2                    # control ticks
    imu_tilt: float = 0.0175            # rad (1 deg)
    gyro: float = 0.01                  # rad/s

    def __post_init__(self) -> None:
        for name in ("mass", "springs", "motors", "joint_damping", "sole_length"):
            _check_range(name, getattr(self, name), 0.0, 0.9)
        for name in ("com", "joint_friction", "contact_shift", "q_noise", "v_noise", "imu_tilt", "gyro"):
            _check_range(name, getattr(self, name))
        for name in ("pyramidal_probability", "self_collision"):
            _check_range(name, getattr(self, name), 0.0, 1.0)
        _check_range("floor_friction", self.floor_friction, 1e-3)
        _check_range("loop_timeconst", self.loop_timeconst, 1e-4, 1.0)
        _check_range("contact_timeconst", self.contact_timeconst, 1e-4, 1.0)
        _check_range("contact_dampratio", self.contact_dampratio, 0.05, 10.0)
        _check_range("contact_solimp0", self.contact_solimp0, 0.0, 0.99)
        _check_range("impratio", self.impratio, 1.0, 100.0)
        _check_range("pybullet_contact_stiffness", self.pybullet_contact_stiffness, 1.0)
        if isinstance(self.latency, bool) or not isinstance(self.latency, int) or not 0 <= self.latency <= 50:
            raise ValueError(f"randomization range latency must be an integer number of ticks in [0, 50], "
                             f"got {self.latency!r}")

    def scaled(self, k: float) -> "RandomizationRanges":
        """Every relative and noise range times ``k`` (absolute ranges shrink towards their nominal)."""
        if not (isinstance(k, (int, float)) and math.isfinite(k) and k >= 0):
            raise ValueError(f"range scale must be a finite number >= 0, got {k!r}")
        rel = {n: min(getattr(self, n) * k, 0.9) for n in ("mass", "springs", "motors", "joint_damping", "sole_length")}
        ab = {n: getattr(self, n) * k for n in ("com", "joint_friction", "contact_shift", "q_noise", "v_noise",
                                                 "imu_tilt", "gyro")}
        return replace(self, **rel, **ab, latency=int(round(self.latency * min(k, 1.0))))


@dataclass(frozen=True)
class PlantDraw:
    """One randomized plant: the concrete values drawn (all tuples, so the draw hashes and
    prints reproducibly; the model cache is keyed on its ``repr``).

    Attributes (empty / nominal when the factor was not drawn):
        seed, factors: what it was drawn from.
        link_scale: ((body, factor), ...) on mass and inertia.
        com_offset: ((body, (dx, dy, dz)), ...) in the body frame, m.
        spring_scale: ((joint, stiffness factor, damping factor), ...).
        motor_strength: per actuator (description order), factor on the delivered torque.
        joint_friction: ((joint, Coulomb friction N m), ...).
        damping_scale: ((joint, factor), ...).
        contact_shift: ((contact, (dx, dy, dz)), ...) in the foot body frame, m.
        sole_scale: ((foot, factor), ...) on the toe-heel distance.
        floor_friction: friction coefficient (None: the backend's setting).
        loop_timeconst: MuJoCo loop-equality solref time constant, s (None: nominal).
        contact_solref, contact_solimp0: MuJoCo contact softness (None: MuJoCo's defaults).
        cone, impratio: MuJoCo friction cone and impratio (None: nominal elliptic / 10).
        pybullet_contact: (stiffness N/m, damping N s/m) or None (rigid contact, nominal).
        pybullet_loop_erp: ERP of PyBullet's loop constraints (None: nominal).
        self_collision: leg-leg collisions on.
        q_noise, v_noise: measurement noise std (rad or m; rad/s or m/s).
        latency_ticks: torque delay, control ticks.
        imu_tilt: (roll, pitch) bias of the measured base orientation, rad.
        gyro_bias: (3,) bias of the measured base angular velocity, rad/s (base frame).
    """

    seed: int = 0
    factors: tuple[str, ...] = ()
    link_scale: tuple = ()
    com_offset: tuple = ()
    spring_scale: tuple = ()
    motor_strength: tuple[float, ...] = ()
    joint_friction: tuple = ()
    damping_scale: tuple = ()
    contact_shift: tuple = ()
    sole_scale: tuple = ()
    floor_friction: float | None = None
    loop_timeconst: float | None = None
    contact_solref: tuple[float, float] | None = None
    contact_solimp0: float | None = None
    cone: str | None = None
    impratio: float | None = None
    pybullet_contact: tuple[float, float] | None = None
    pybullet_loop_erp: float | None = None
    self_collision: bool = False
    q_noise: float = 0.0
    v_noise: float = 0.0
    latency_ticks: int = 0
    imu_tilt: tuple[float, float] = (0.0, 0.0)
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def label(self) -> str:
        """Short name used in robot names and run folders, e.g. ``plant7`` or ``plant7-mass``."""
        return f"plant{self.seed}" if set(self.factors) == set(FACTORS) else f"plant{self.seed}-{'+'.join(self.factors)}"

    def to_dict(self) -> dict:
        """JSON-ready dict of every drawn value (for summary.json)."""
        return _listify(asdict(self))

    def motor_strength_array(self, nu: int) -> np.ndarray:
        """(nu,) delivered-torque factors (ones when not drawn)."""
        if not self.motor_strength:
            return np.ones(nu)
        if len(self.motor_strength) != nu:
            raise ValueError(f"plant draw has {len(self.motor_strength)} motor strengths, the robot {nu} motors")
        return np.asarray(self.motor_strength, dtype=float)

    # ------------------------------------------------------------------ description
    def apply(self, desc: RobotDescription) -> RobotDescription:
        """A copy of ``desc`` with the description-level factors applied (masses, COMs,
        springs, joint friction and damping, contact points)."""
        out = copy.deepcopy(desc)
        bodies = {b.name: b for b in out.bodies}
        joints = {b.joint.name: b.joint for b in out.bodies}
        for name, k in self.link_scale:
            b = bodies[name]
            b.inertial = Inertial(b.inertial.mass * k, b.inertial.com, b.inertial.inertia * k)
        for name, d in self.com_offset:
            b = bodies[name]
            b.inertial = Inertial(b.inertial.mass, b.inertial.com + np.asarray(d), b.inertial.inertia)
        for name, ks, kd in self.spring_scale:
            joints[name].stiffness *= ks
            joints[name].damping *= kd
        for name, k in self.damping_scale:
            joints[name].damping *= k
        for name, f in self.joint_friction:
            joints[name].frictionloss = f
        if self.contact_shift or self.sole_scale:
            out.contacts = _moved_contacts(out.contacts, dict(self.contact_shift), dict(self.sole_scale))
        out.name = f"{desc.name}+{self.label}"
        out.validate()
        return out


def _moved_contacts(contacts: list[ContactPoint], shift: dict, sole: dict) -> list[ContactPoint]:
    moved = [copy.deepcopy(c) for c in contacts]
    by_foot: dict[str, list[ContactPoint]] = {}
    for c in moved:
        by_foot.setdefault(c.foot, []).append(c)
    for foot, pts in by_foot.items():  # sole length about the foot's centre
        k = sole.get(foot, 1.0)
        centre = np.mean([c.point for c in pts], axis=0)
        for c in pts:
            c.point = centre + k * (c.point - centre)
    for c in moved:
        if c.name in shift:
            c.point = c.point + np.asarray(shift[c.name])
    return moved


def _listify(x):
    if isinstance(x, dict):
        return {k: _listify(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_listify(v) for v in x]
    return x


def _sole_plane_shift(rng: np.random.Generator, up: np.ndarray, bound: float) -> tuple[float, float, float]:
    """A shift (3,) in the plane normal to ``up`` with each in-plane coordinate in [-bound, bound]."""
    up = np.asarray(up, float) / np.linalg.norm(up)
    a = np.cross(up, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 1e-6:
        a = np.cross(up, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    d = rng.uniform(-bound, bound) * a + rng.uniform(-bound, bound) * b
    return tuple(float(x) for x in d)


def _log_uniform(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    lo, hi = lo_hi
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def draw_plant(seed: int, desc: RobotDescription | None = None, factors="all",
               ranges: RandomizationRanges = RandomizationRanges(),
               spring_joints: tuple[str, ...] | None = None) -> PlantDraw:
    """Draw a randomized plant, reproducibly from ``seed``.

    Args:
        seed: integer >= 0.
        desc: the nominal description the draw is for (default: Cassie's).
        factors: ``"all"``, one name or a list of names from :data:`FACTORS`.
        ranges: how far each factor may go.
        spring_joints: joints whose stiffness/damping the ``springs`` factor changes
            (default: the joints with a stiffness in ``desc``).

    Raises:
        ValueError: bad seed, unknown factor (the message lists the known ones).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"plant seed must be an integer >= 0, got {seed!r}")
    names = parse_factors(factors)
    if not isinstance(ranges, RandomizationRanges):
        raise ValueError(f"ranges must be a RandomizationRanges, got {ranges!r}")
    if desc is None:
        from . import cassie

        desc = cassie.build_description()
    r = ranges
    values: dict = {}

    def rng(factor: str) -> np.random.Generator:
        return np.random.default_rng([int(seed), FACTORS.index(factor)])

    massive = [b for b in desc.bodies if b.inertial.mass > 1e-4]
    if "mass" in names:
        g = rng("mass")
        values["link_scale"] = tuple((b.name, float(1 + g.uniform(-r.mass, r.mass))) for b in massive)
    if "com" in names:
        g = rng("com")
        values["com_offset"] = tuple((b.name, tuple(float(x) for x in g.uniform(-r.com, r.com, 3))) for b in massive)
    if "springs" in names:
        g = rng("springs")
        springs = spring_joints if spring_joints is not None else tuple(j.name for j in desc.springs)
        values["spring_scale"] = tuple((j, float(1 + g.uniform(-r.springs, r.springs)),
                                        float(1 + g.uniform(-r.springs, r.springs))) for j in springs)
    if "motors" in names:
        g = rng("motors")
        values["motor_strength"] = tuple(float(1 + g.uniform(-r.motors, r.motors)) for _ in desc.actuators)
    if "joint_friction" in names:
        g = rng("joint_friction")
        values["joint_friction"] = tuple((a.joint, float(g.uniform(0.0, r.joint_friction))) for a in desc.actuators)
        values["damping_scale"] = tuple((j.name, float(1 + g.uniform(-r.joint_damping, r.joint_damping)))
                                        for j in desc.joints if j.damping > 0 and j.stiffness == 0)
    if "contacts" in names:
        g = rng("contacts")
        values["contact_shift"] = tuple((c.name, _sole_plane_shift(g, c.up, r.contact_shift)) for c in desc.contacts)
        feet = sorted({c.foot for c in desc.contacts})
        values["sole_scale"] = tuple((f, float(1 + g.uniform(-r.sole_length, r.sole_length))) for f in feet)
    if "floor_friction" in names:
        values["floor_friction"] = float(rng("floor_friction").uniform(*r.floor_friction))
    if "loop_compliance" in names:
        g = rng("loop_compliance")
        tc = _log_uniform(g, r.loop_timeconst)
        values["loop_timeconst"] = tc
        # PyBullet: the same softness as an error-reduction parameter (0.2 nominal, lower is softer)
        lo, hi = r.loop_timeconst
        s = math.log(tc / lo) / math.log(hi / lo) if hi > lo else 0.0
        values["pybullet_loop_erp"] = float(0.2 * 10 ** (-s))
    if "contact_softness" in names:
        g = rng("contact_softness")
        values["contact_solref"] = (float(g.uniform(*r.contact_timeconst)), float(g.uniform(*r.contact_dampratio)))
        values["contact_solimp0"] = float(g.uniform(*r.contact_solimp0))
        values["cone"] = "pyramidal" if g.uniform() < r.pyramidal_probability else "elliptic"
        values["impratio"] = float(g.uniform(*r.impratio))
        k = _log_uniform(g, r.pybullet_contact_stiffness)
        # damping ratio of the drawn dampratio on ~15 kg carried by one foot
        values["pybullet_contact"] = (k, float(2.0 * values["contact_solref"][1] * math.sqrt(k * 15.0)))
    if "self_collision" in names:
        values["self_collision"] = bool(rng("self_collision").uniform() < r.self_collision)
    if "sensor_noise" in names:
        g = rng("sensor_noise")
        values["q_noise"] = float(g.uniform(0.0, r.q_noise))
        values["v_noise"] = float(g.uniform(0.0, r.v_noise))
    if "latency" in names:
        values["latency_ticks"] = int(rng("latency").integers(0, r.latency + 1))
    if "imu_bias" in names:
        g = rng("imu_bias")
        values["imu_tilt"] = tuple(float(x) for x in g.uniform(-r.imu_tilt, r.imu_tilt, 2))
        values["gyro_bias"] = tuple(float(x) for x in g.uniform(-r.gyro, r.gyro, 3))
    return PlantDraw(seed=int(seed), factors=tuple(f for f in FACTORS if f in names), **values)


def parse_factors(factors) -> set[str]:
    """``"all"``, a name, a comma-separated string or a list of names -> set of factor names."""
    if isinstance(factors, str):
        factors = FACTORS if factors == "all" else [f.strip() for f in factors.split(",") if f.strip()]
    try:
        names = list(factors)
    except TypeError:
        raise ValueError(f"factors must be 'all' or a list of names from {list(FACTORS)}, got {factors!r}") from None
    bad = [f for f in names if f not in FACTORS]
    if bad or not names:
        raise ValueError(f"unknown plant factor(s) {bad or names!r}; known: all, {', '.join(FACTORS)}")
    return set(names)


__all__ = ["FACTORS", "RandomizationRanges", "PlantDraw", "draw_plant", "parse_factors"]
