"""Bring your own robot: a :class:`RobotSpec` says what stepwise must know beyond the URDF/MJCF.

A URDF or MJCF file gives the tree, the masses, the joint axes and limits. What a legged
controller needs on top is small and is what a :class:`RobotSpec` holds:

* ``base``: the floating-base link (the URDF root link);
* ``feet``: for each foot, the link it is on and its sole contact points (one point: a point
  foot; two: a line foot, front first; three or more: a flat sole). Points are given in the
  link frame, or taken from the link's collision spheres (``spheres = true``);
* ``actuated``: which joints have a motor (globs over joint names; default all), with torque
  limits (default: the URDF ``effort``), gears and armatures (reflected rotor inertia);
* ``loops``: ball constraints closing kinematic loops, if any;
* ``stand``: a standing-pose hint: some joint angles, a base height, and the joints the
  stance solve may move so that every contact point touches the floor.

The same spec loads from a small TOML file (:func:`load_spec`)::

    name = "bolt"
    urdf = "bolt.urdf"                  # relative to the TOML file ($VARS and ~ expanded)
    base = "base_link"
    torque_limits = { "*" = 2.7 }

    [[feet]]
    name = "left"
    body = "FL_FOOT"
    points = [[0.0, 0.0, -0.0175]]
    radius = 0.0175

    [stand]
    height = 0.32
    angles = { FL_HFE = 0.6, FL_KFE = -1.2 }

An optional ``[gait]`` table says how a biped walks (``walk.py --robot my_robot.toml``); every
key may be left out and is then derived from the model (``walking.gaits.spec_gait``), see
:class:`GaitSpec`::

    [gait]
    T = 0.2                             # step time, s
    z0 = 0.3                            # COM height above the stance foot, m
    step_width = 0.2                    # lateral step of the gait's period-2 orbit, m
    step_limits = { sagittal_max = 0.3, lateral_min = 0.05, lateral_max = 0.4 }

and what a humanoid's QP needs besides (all optional; see :class:`GaitSpec`)::

    torso_frame = "torso_link"          # an orientation task on the torso (roll, pitch 0, yaw the heading)
    pivot_weight = 100.0                # flat feet: the centre of pressure asked at the sole centre
    transfer_time = 0.03                # s of load transfer to the new stance foot at a touchdown
    cop_scale = 0.6                     # the centre of pressure kept inside 60 % of the sole
    held_joints = { "waist_*" = [1000.0, 15.0] }   # joints held by a PD outside the QP: [kp, kd]

Every check raises :class:`SpecError` (a ValueError) whose message starts with the bad field,
e.g. ``feet[1].body: no link 'FR_FOT' in bolt.urdf``.
"""

from __future__ import annotations

import fnmatch
import math
import os
from dataclasses import MISSING, dataclass, field, fields
from typing import Any

from .validation import is_number

VISUAL_CHOICES = ("visual", "collision", "none")


class SpecError(ValueError):
    """A bad robot spec; the message names the field (``feet[0].points``, ``stand.height``...)."""


@dataclass
class FootSpec:
    """One foot.

    Attributes:
        name: foot name used by the controller (``"left"``, ``"FL"``...); unique.
        body: link carrying the sole (a massless link fixed to a body is allowed).
        points: sole contact points in the ``body`` frame, m, each ``(x, y, z)``: the lowest point
            of the contact sphere. Empty with ``spheres = True``.
        point_names: one name per point (default ``<foot>_0``, ``<foot>_1``...).
        radius: contact-sphere radius used by the simulators, m.
        up: sole normal in the ``body`` frame (the sphere centre is ``point + radius * up``).
        spheres: take the points from the collision spheres of ``body`` (their lowest points along
            ``up``, their radius); those spheres are removed from the link's collisions.
        drop_collision_spheres: remove the collision spheres of ``body`` (when ``points`` replace them).
    """

    name: str
    body: str
    points: list[tuple[float, float, float]] = field(default_factory=list)
    point_names: list[str] = field(default_factory=list)
    radius: float = 0.005
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    spheres: bool = False
    drop_collision_spheres: bool = False


@dataclass
class LoopSpec:
    """A loop closure: ``point1`` in ``body1``'s frame coincides with ``point2`` in ``body2``'s."""

    name: str
    body1: str
    point1: tuple[float, float, float]
    body2: str
    point2: tuple[float, float, float]


@dataclass
class StandSpec:
    """Standing-pose hint (solved so that every contact point is on the floor).

    Attributes:
        height: initial guess of the base height, m.
        angles: joint name -> angle (rad) of the pose; other joints start at 0.
        free_joints: joints the stance solve may move besides the base height (e.g. ankle
            pitch so that flat soles lie flat); the others keep ``angles``.
    """

    height: float
    angles: dict[str, float] = field(default_factory=dict)
    free_joints: list[str] = field(default_factory=list)


@dataclass
class StepLimitsSpec:
    """Step-size limits of a gait, m (None: derived). ``|u_x| <= sagittal_max``; the lateral step
    ``|u_y|`` in ``[lateral_min, lateral_max]``."""

    sagittal_max: float | None = None
    lateral_min: float | None = None
    lateral_max: float | None = None


@dataclass
class GaitSpec:
    """How a biped walks: the spec file's optional ``[gait]`` table. Every field may be left out
    (None): ``walking.gaits.spec_gait`` then derives it from the model.

    Attributes:
        T: single-support (step) time, s.
        z0: COM height above the stance foot, m.
        step_width: lateral step of the period-2 orbit when stepping in place, m.
        swing_height: peak of the swing foot's Bezier (its ``z_max``), m.
        step_limits: see :class:`StepLimitsSpec`.
        profile: the default velocity plateaus, ``"vx:vy:seconds,..."``.
        fall_height: the base below this height above the floor has fallen, m.
        touchdown_force: normal force on the swing foot that ends a step, N.
        torso_frame: a body above the base (a humanoid's torso) given an orientation task in the
            QP (roll and pitch 0, yaw the heading; the walking quality reports its tilt).
        pivot_weight: weight of the QP rows asking the LIP acceleration about the stance pivot
            (the centre of pressure of a flat foot at the sole centre); 0 or None: none.
        transfer_time: load transfer at a touchdown, s (the old stance foot a contact of the QP
            whose force bound ramps to 0); 0 or None: none.
        cop_scale: fraction of the sole's extent the QP may put the centre of pressure in.
        held_joints: joint glob -> ``[kp, kd]``: joints held by a joint PD outside the QP
            (:mod:`wbc.held`); empty: the QP drives every motor.
        held_mode: how the QP sees the held joints: ``"torque"`` (their PD torques known) or
            ``"acceleration"`` (their accelerations prescribed); default torque.
    """

    T: float | None = None
    z0: float | None = None
    step_width: float | None = None
    swing_height: float | None = None
    step_limits: StepLimitsSpec = field(default_factory=StepLimitsSpec)
    profile: str | None = None
    fall_height: float | None = None
    touchdown_force: float | None = None
    torso_frame: str | None = None
    pivot_weight: float | None = None
    transfer_time: float | None = None
    cop_scale: float | None = None
    held_joints: dict[str, list[float]] = field(default_factory=dict)
    held_mode: str | None = None

    def validate(self) -> None:
        """Check the values given; raise :class:`SpecError` naming the field (``gait.T``...)."""
        for name in ("T", "z0", "step_width", "swing_height", "fall_height", "touchdown_force", "pivot_weight",
                     "transfer_time", "cop_scale"):
            value = getattr(self, name)
            if value is not None:
                _number(f"gait.{name}", value, low=0.0,
                        strict=name not in ("touchdown_force", "pivot_weight", "transfer_time"))
        if self.cop_scale is not None and self.cop_scale > 1.0:
            raise SpecError(f"gait.cop_scale: must be in (0, 1], got {self.cop_scale!r}")
        if self.torso_frame is not None:
            _name("gait.torso_frame", self.torso_frame)
        if not isinstance(self.held_joints, dict):
            raise SpecError(f"gait.held_joints: expected a table joint glob -> [kp, kd], got {self.held_joints!r}")
        for pat, gains in self.held_joints.items():
            if not isinstance(gains, (list, tuple)) or len(gains) != 2:
                raise SpecError(f"gait.held_joints.{pat}: expected [kp, kd], got {gains!r}")
            for k, g in zip(("kp", "kd"), gains):
                _number(f"gait.held_joints.{pat}.{k}", g, low=0.0)
        if self.held_mode is not None and self.held_mode not in ("torque", "acceleration"):
            raise SpecError(f"gait.held_mode: must be 'torque' or 'acceleration', got {self.held_mode!r}")
        if self.T is not None and not 0.1 <= self.T <= 1.0:
            raise SpecError(f"gait.T: must be in [0.1, 1] s, got {self.T!r}")
        if not isinstance(self.step_limits, StepLimitsSpec):
            raise SpecError(f"gait.step_limits: expected a table, got {self.step_limits!r}")
        for name in ("sagittal_max", "lateral_min", "lateral_max"):
            value = getattr(self.step_limits, name)
            if value is not None:
                _number(f"gait.step_limits.{name}", value, low=0.0, strict=name != "lateral_min")
        lo, hi = self.step_limits.lateral_min, self.step_limits.lateral_max
        if lo is not None and hi is not None and lo > hi:
            raise SpecError(f"gait.step_limits.lateral_min: {lo!r} exceeds lateral_max {hi!r}")
        if self.profile is not None and (not isinstance(self.profile, str) or not self.profile.strip()):
            raise SpecError(f"gait.profile: expected plateaus \"vx:vy:seconds,...\", got {self.profile!r}")


@dataclass
class RobotSpec:
    """What stepwise needs beyond the URDF/MJCF (see the module docstring).

    Attributes:
        name: robot name (cache folders, summaries).
        base: floating-base link.
        feet: the feet (at least one).
        stand: standing-pose hint.
        actuated: globs over joint names of the motor-driven joints (default: all). Others are passive.
        torque_limits: glob -> joint-side torque limit, N m (first match wins; default the URDF effort).
        gears: glob -> gear ratio (default 1): the motor limit is ``torque limit / gear``.
        armature: glob -> reflected rotor inertia, kg m^2 (default 0).
        damping: glob -> joint viscous damping, N m s/rad (default: the URDF's).
        loops: loop closures.
        leg_links: globs over link names scaled by ``leg_mass_scale`` variants.
        visuals: ``"visual"`` (URDF visual meshes; STL/OBJ only), ``"collision"`` (show the
            collision meshes instead, e.g. when the visuals are COLLADA) or ``"none"``.
        mesh_dirs: folders searched (by file name) for mesh files; default: found from the
            ``package://`` path next to the URDF.
        friction: sliding friction with the floor.
    """

    name: str
    base: str
    feet: list[FootSpec]
    stand: StandSpec
    actuated: list[str] = field(default_factory=lambda: ["*"])
    torque_limits: dict[str, float] = field(default_factory=dict)
    gears: dict[str, float] = field(default_factory=dict)
    armature: dict[str, float] = field(default_factory=dict)
    damping: dict[str, float] = field(default_factory=dict)
    loops: list[LoopSpec] = field(default_factory=list)
    leg_links: list[str] = field(default_factory=list)
    visuals: str = "visual"
    mesh_dirs: list[str] = field(default_factory=list)
    friction: float = 1.0

    def validate(self) -> None:
        """Check types and values that need no robot file; raise :class:`SpecError` naming the field."""
        _name("name", self.name)
        _name("base", self.base)
        if not isinstance(self.feet, (list, tuple)) or not self.feet:
            raise SpecError("feet: give at least one foot")
        seen: set[str] = set()
        for i, f in enumerate(self.feet):
            where = f"feet[{i}]"
            if not isinstance(f, FootSpec):
                raise SpecError(f"{where}: expected a FootSpec, got {type(f).__name__}")
            _name(f"{where}.name", f.name)
            if f.name in seen:
                raise SpecError(f"{where}.name: duplicate foot {f.name!r}")
            seen.add(f.name)
            _name(f"{where}.body", f.body)
            if f.spheres and f.points:
                raise SpecError(f"{where}.points: give points or spheres = true, not both")
            if not f.spheres and not f.points:
                raise SpecError(f"{where}.points: a foot needs at least one contact point (or spheres = true)")
            for k, p in enumerate(f.points):
                _vec3(f"{where}.points[{k}]", p)
            if f.point_names and len(f.point_names) != len(f.points):
                raise SpecError(f"{where}.point_names: {len(f.point_names)} names for {len(f.points)} points")
            for k, n in enumerate(f.point_names):
                _name(f"{where}.point_names[{k}]", n)
            _number(f"{where}.radius", f.radius, low=0.0, strict=True)
            up = _vec3(f"{where}.up", f.up)
            if abs(math.sqrt(sum(x * x for x in up)) - 1.0) > 1e-6:
                raise SpecError(f"{where}.up: must be a unit vector, got {list(up)}")
        if not isinstance(self.stand, StandSpec):
            raise SpecError(f"stand: expected a StandSpec, got {type(self.stand).__name__}")
        _number("stand.height", self.stand.height, low=0.0, strict=True)
        if not isinstance(self.stand.angles, dict):
            raise SpecError("stand.angles: expected a table joint name -> angle (rad)")
        for j, a in self.stand.angles.items():
            _number(f"stand.angles.{j}", a)
        _names("stand.free_joints", self.stand.free_joints)
        _names("actuated", self.actuated)
        for key, low, strict in (("torque_limits", 0.0, True), ("gears", 0.0, True), ("armature", 0.0, False),
                                 ("damping", 0.0, False)):
            table = getattr(self, key)
            if not isinstance(table, dict):
                raise SpecError(f"{key}: expected a table joint glob -> number")
            for pat, v in table.items():
                _number(f"{key}.{pat}", v, low=low, strict=strict)
        for i, lc in enumerate(self.loops):
            if not isinstance(lc, LoopSpec):
                raise SpecError(f"loops[{i}]: expected a LoopSpec, got {type(lc).__name__}")
            _name(f"loops[{i}].name", lc.name)
            for attr in ("body1", "body2"):
                _name(f"loops[{i}].{attr}", getattr(lc, attr))
            for attr in ("point1", "point2"):
                _vec3(f"loops[{i}].{attr}", getattr(lc, attr))
        _names("leg_links", self.leg_links)
        if self.visuals not in VISUAL_CHOICES:
            raise SpecError(f"visuals: must be one of {', '.join(VISUAL_CHOICES)}, got {self.visuals!r}")
        _names("mesh_dirs", self.mesh_dirs)
        _number("friction", self.friction, low=0.0, strict=True)

    # ------------------------------------------------------------------ lookups
    def lookup(self, table: str, joint: str) -> float | None:
        """Value of the first glob of ``table`` (``torque_limits``...) matching ``joint``, None if none does."""
        for pat, v in getattr(self, table).items():
            if fnmatch.fnmatchcase(joint, pat):
                return float(v)
        return None

    def is_actuated(self, joint: str) -> bool:
        return any(fnmatch.fnmatchcase(joint, p) for p in self.actuated)


# ---------------------------------------------------------------------- checks
def _name(where: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SpecError(f"{where}: expected a non-empty name, got {value!r}")
    return value


def _names(where: str, value: Any) -> None:
    if not isinstance(value, (list, tuple)):
        raise SpecError(f"{where}: expected a list of names, got {value!r}")
    for k, v in enumerate(value):
        _name(f"{where}[{k}]", v)


def _number(where: str, value: Any, low: float | None = None, strict: bool = False) -> float:
    if not is_number(value):
        raise SpecError(f"{where}: expected a finite number, got {value!r}")
    if low is not None and (value < low or (strict and value == low)):
        raise SpecError(f"{where}: must be {'>' if strict else '>='} {low:g}, got {value!r}")
    return float(value)


def _vec3(where: str, value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise SpecError(f"{where}: expected 3 numbers (x, y, z), got {value!r}")
    return tuple(_number(f"{where}[{k}]", v) for k, v in enumerate(value))  # type: ignore[return-value]


# ---------------------------------------------------------------------- TOML
def _from_table(cls, table: Any, where: str, nested: dict[str, Any] | None = None):
    """A dataclass ``cls`` from a TOML table; unknown or missing keys raise SpecError naming them."""
    if not isinstance(table, dict):
        raise SpecError(f"{where or 'spec'}: expected a table, got {table!r}")
    names = {f.name: f for f in fields(cls)}
    prefix = f"{where}." if where else ""
    for key in table:
        if key not in names:
            raise SpecError(f"{prefix}{key}: unknown field (known: {', '.join(names)})")
    kwargs = {}
    for name, f in names.items():
        if name not in table:
            if f.default is MISSING and f.default_factory is MISSING:
                raise SpecError(f"{prefix}{name}: missing")
            continue
        value = table[name]
        if nested and name in nested:
            value = nested[name](value, f"{prefix}{name}")
        elif isinstance(value, list) and name in ("points", "point1", "point2", "up"):
            value = [tuple(v) if isinstance(v, list) else v for v in value] if name == "points" else tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def _list_of(cls):
    def convert(value: Any, where: str):
        if not isinstance(value, list):
            raise SpecError(f"{where}: expected an array of tables ([[{where}]])")
        return [_from_table(cls, v, f"{where}[{i}]") for i, v in enumerate(value)]

    return convert


def spec_from_dict(table: dict[str, Any]) -> tuple[RobotSpec, dict[str, str]]:
    """A validated :class:`RobotSpec` from a parsed TOML table, and the source keys (``urdf``/``mjcf``)."""
    if not isinstance(table, dict):
        raise SpecError(f"spec: expected a table, got {table!r}")
    table = dict(table)
    table.pop("gait", None)  # how it walks: gait_spec_from_dict (not part of the model's spec)
    sources = {k: table.pop(k) for k in ("urdf", "mjcf") if k in table}
    for k, v in sources.items():
        _name(k, v)
    spec = _from_table(RobotSpec, table, "", nested={
        "feet": _list_of(FootSpec), "loops": _list_of(LoopSpec),
        "stand": lambda v, where: _from_table(StandSpec, v, where)})
    spec.validate()
    return spec, sources


def _read_toml(path: str) -> dict[str, Any]:
    """The parsed spec file ``path``; :class:`SpecError` names a missing or invalid file."""
    import tomllib

    if not os.path.isfile(path):
        raise SpecError(f"spec file not found: {path}")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise SpecError(f"{path}: not valid TOML ({err})") from None


def load_spec(path: str) -> tuple[RobotSpec, str, str]:
    """Read a spec TOML file.

    Returns:
        the validated spec, the robot file it names (``urdf = ...`` or ``mjcf = ...``, relative
        paths taken from the TOML's folder) and its kind ``"urdf"`` or ``"mjcf"``.
    """
    table = _read_toml(path)
    if sum(k in table for k in ("urdf", "mjcf")) != 1:
        raise SpecError("urdf: name the robot file with exactly one of urdf = \"...\" or mjcf = \"...\"")
    spec, sources = spec_from_dict(table)
    kind, file = next(iter(sources.items()))
    here = os.path.dirname(os.path.abspath(path))
    file = os.path.join(here, os.path.expanduser(os.path.expandvars(file)))
    if not os.path.isfile(file):
        raise SpecError(f"{kind}: file not found: {file}")
    spec.mesh_dirs = [os.path.join(here, os.path.expanduser(os.path.expandvars(d))) for d in spec.mesh_dirs]
    return spec, file, kind


def gait_spec_from_dict(table: dict[str, Any]) -> GaitSpec:
    """The validated :class:`GaitSpec` of a parsed spec file's ``[gait]`` table (an empty one if
    there is none); unknown keys raise :class:`SpecError` naming them."""
    gait = table.get("gait", {}) if isinstance(table, dict) else {}
    spec = _from_table(GaitSpec, gait, "gait",
                       nested={"step_limits": lambda v, where: _from_table(StepLimitsSpec, v, where)})
    spec.validate()
    return spec


def load_gait_spec(path: str) -> GaitSpec:
    """The :class:`GaitSpec` of a spec TOML file (its ``[gait]`` table; all fields None without one)."""
    table = _read_toml(path)
    return gait_spec_from_dict(table)
