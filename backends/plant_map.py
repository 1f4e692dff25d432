"""The map between a user-supplied plant file and the controller's nominal robot model.

A :class:`PlantMap` says which plant body is the floating base, where the controller's base
frame sits on it, which plant joint measures each controller joint (name, sign, offset),
which plant actuator drives each actuated controller joint (name, gear), which plant geoms
are each controller contact point, and which geoms are the floor. It is read from a TOML
file by :func:`load_plant_map` (format: ``docs/user-plant.md``)::

    base_body = "torso"
    floor = ["ground"]                       # optional; default: every geom of the world body

    [base_offset]                            # optional; controller base frame in base_body
    xyz = [0.0, 0.0, 0.0]                    # m
    rpy = [0.0, 0.0, 0.0]                    # rad, R = Rz(yaw) Ry(pitch) Rx(roll)

    [joints]                                 # q_controller = sign * q_plant + offset
    "left-knee-op" = { plant = "LeftKnee", sign = -1, offset = 0.0 }
    "left-roll-op" = "LeftHipRoll"           # shorthand: sign +1, offset 0
    "left-tarsus-crank-joint" = { plant = "LeftFootCrank", estimate = true }   # set on reset only

    [actuators]                              # plant ctrl = sign * tau_joint / gear
    "left-knee-op" = { plant = "LeftKneeMotor", gear = 16.0 }
    "left-roll-op" = "LeftHipRollMotor"      # shorthand: gear read from the plant actuator

    [contacts]
    "left-toe" = ["LeftToe"]                 # one or more plant geoms (URDF: links), or
    "left-heel" = { body = "LeftFoot" }      # every collision geom of a plant body

    [check]                                  # optional: the fit check (backends.plant_fit)
    position = 0.005                         # any FitTolerance field
    skip_bodies = ["left-achilles-rod"]      # same-named bodies left out of the FK comparison

    [loops]                                  # PyBullet URDF plants only: the loop closures
    "left-rod" = { body1 = "LeftRod", point1 = [0.5, 0, 0], body2 = "LeftHip", point2 = [0, 0, 0.045] }

A plant geom may serve several contact points of one controller body (a sole for toe and
heel): each floor contact on it goes to the nearest of those points. The loader checks the
file on its own (types, signs, finite numbers, unknown keys, duplicates, tolerance names);
the names are checked against the plant by :func:`backends.plant_files.check_plant_files`
and against the robot by the backend (:class:`backends.user_plant.UserPlantBackend`).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass, field, fields, replace

import numpy as np

from robots.spatial import rpy_to_matrix  # Rz(yaw) Ry(pitch) Rx(roll)

__all__ = ["JointMap", "ActuatorMap", "LoopMap", "PlantMap", "load_plant_map", "rpy_to_matrix"]

_TOP_KEYS = ("base_body", "base_offset", "floor", "joints", "actuators", "contacts", "check", "loops")


@dataclass(frozen=True)
class JointMap:
    """One controller joint measured by one plant joint: ``q_controller = sign * q_plant + offset``.

    Attributes:
        plant: plant joint name (a 1-DOF hinge or slide).
        sign: +1.0 or -1.0 (-1: the plant's axis points the other way).
        offset: rad (or m), the controller angle at plant angle 0.
        estimate: passive loop joints only: the plant joint is set on reset and compared by the
            fit check, but the controller's value is computed from its own loops every tick
            (use it to pin the assembly branch of a linkage the plant solves differently).
    """

    plant: str
    sign: float = 1.0
    offset: float = 0.0
    estimate: bool = False


@dataclass(frozen=True)
class ActuatorMap:
    """The plant actuator driving one actuated controller joint: ``ctrl = sign * tau_joint / gear``.

    Attributes:
        plant: plant actuator name (a torque motor on the mapped joint).
        gear: joint torque per unit of ctrl; None: read from the plant (its gear times its gain).
    """

    plant: str
    gear: float | None = None


@dataclass(frozen=True)
class LoopMap:
    """One loop closure of a plant whose file cannot hold it (URDF): ``point1`` on ``body1``
    coincides with ``point2`` on ``body2``.

    Attributes:
        name: the loop's name (the map key).
        body1, body2: plant link names.
        point1, point2: (3,) points in those links' frames, m.
    """

    name: str
    body1: str
    point1: tuple[float, float, float]
    body2: str
    point2: tuple[float, float, float]


@dataclass(frozen=True)
class PlantMap:
    """Names and conventions relating a user plant to the controller model (see the module docstring).

    Attributes:
        base_body: the plant body carrying the floating base (a free joint on it or on a
            top-level ancestor it is welded to).
        base_offset_xyz: (3,) position of the controller's base frame in ``base_body``'s frame, m.
        base_offset_rpy: (3,) its orientation, roll-pitch-yaw, rad.
        joints: controller joint name -> :class:`JointMap`.
        actuators: controller actuated joint name -> :class:`ActuatorMap`.
        contacts: controller contact point name -> plant geom names (URDF plants: link names).
        contact_bodies: controller contact point name -> plant body names whose collision
            geoms are its contact geoms (with ``contacts``, if both are given).
        floor: plant floor geom names; None: every geom of the world body.
        tolerance: ``[check]`` overrides of :class:`backends.plant_fit.FitTolerance` fields.
        skip_bodies: plant body names left out of the fit check's FK comparison.
        loops: loop closures of a URDF plant (``[loops]``).
        source: the file it was read from ("" if built in code).
    """

    base_body: str
    joints: dict[str, JointMap]
    actuators: dict[str, ActuatorMap] = field(default_factory=dict)
    contacts: dict[str, tuple[str, ...]] = field(default_factory=dict)
    base_offset_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    base_offset_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    floor: tuple[str, ...] | None = None
    contact_bodies: dict[str, tuple[str, ...]] = field(default_factory=dict)
    tolerance: dict[str, float] = field(default_factory=dict)
    skip_bodies: tuple[str, ...] = ()
    loops: tuple[LoopMap, ...] = ()
    source: str = ""

    @property
    def base_offset(self) -> np.ndarray:
        """(4, 4) pose of the controller's base frame in the plant's ``base_body`` frame."""
        t = np.eye(4)
        t[:3, :3] = rpy_to_matrix(self.base_offset_rpy)
        t[:3, 3] = self.base_offset_xyz
        return t

    def with_joint(self, name: str, sign: float | None = None, offset: float | None = None) -> "PlantMap":
        """A copy with the sign and/or offset of controller joint ``name`` changed."""
        if name not in self.joints:
            raise ValueError(f"joint {name!r} is not in the plant map")
        jm = self.joints[name]
        new = replace(jm, sign=jm.sign if sign is None else float(sign),
                      offset=jm.offset if offset is None else float(offset))
        return replace(self, joints={**self.joints, name: new})

    def to_toml(self) -> str:
        """The map as TOML text that :func:`load_plant_map` reads back."""

        def s(x: str) -> str:
            return '"' + x.replace("\\", "\\\\").replace('"', '\\"') + '"'

        def f(x: float) -> str:
            return repr(float(x))

        lines = [f"base_body = {s(self.base_body)}"]
        if self.floor is not None:
            lines.append(f"floor = [{', '.join(s(g) for g in self.floor)}]")
        lines += ["", "[base_offset]", f"xyz = [{', '.join(f(x) for x in self.base_offset_xyz)}]",
                  f"rpy = [{', '.join(f(x) for x in self.base_offset_rpy)}]", "", "[joints]"]
        for name, jm in self.joints.items():
            est = ", estimate = true" if jm.estimate else ""
            lines.append(f"{s(name)} = {{ plant = {s(jm.plant)}, sign = {int(jm.sign)}, offset = {f(jm.offset)}{est} }}")
        lines += ["", "[actuators]"]
        for name, am in self.actuators.items():
            gear = "" if am.gear is None else f", gear = {f(am.gear)}"
            lines.append(f"{s(name)} = {{ plant = {s(am.plant)}{gear} }}")
        lines += ["", "[contacts]"]

        def names(xs) -> str:
            return f"[{', '.join(s(x) for x in xs)}]"

        for name in dict.fromkeys([*self.contacts, *self.contact_bodies]):
            geoms, bodies = self.contacts.get(name), self.contact_bodies.get(name)
            if bodies is None:
                lines.append(f"{s(name)} = {names(geoms)}")
            else:
                lines.append(f"{s(name)} = {{ body = {names(bodies)}" + (f", geoms = {names(geoms)}" if geoms else "")
                             + " }")
        if self.tolerance or self.skip_bodies:
            lines += ["", "[check]"]
            lines += [f"{k} = {f(v)}" for k, v in self.tolerance.items()]
            if self.skip_bodies:
                lines.append(f"skip_bodies = {names(self.skip_bodies)}")
        if self.loops:
            lines += ["", "[loops]"]
            for lp in self.loops:
                lines.append(f"{s(lp.name)} = {{ body1 = {s(lp.body1)}, point1 = [{', '.join(f(x) for x in lp.point1)}], "
                             f"body2 = {s(lp.body2)}, point2 = [{', '.join(f(x) for x in lp.point2)}] }}")
        return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ loading
class _Reader:
    """Validation helpers that prefix every message with the file name."""

    def __init__(self, path: str) -> None:
        self.path = path

    def error(self, where: str, msg: str) -> ValueError:
        return ValueError(f"plant map {self.path}: {where}: {msg}")

    def name(self, value, where: str) -> str:
        if not isinstance(value, str) or not value.strip():
            raise self.error(where, f"must be a non-empty string, got {value!r}")
        return value

    def number(self, value, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(where, f"must be a number, got {value!r}")
        if not math.isfinite(value):
            raise self.error(where, f"must be finite, got {value!r}")
        return float(value)

    def vector3(self, value, where: str) -> tuple[float, float, float]:
        if not isinstance(value, list) or len(value) != 3:
            raise self.error(where, f"must be a list of 3 numbers, got {value!r}")
        return tuple(self.number(v, f"{where}[{i}]") for i, v in enumerate(value))  # type: ignore[return-value]

    def names(self, value, where: str) -> tuple[str, ...]:
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value:
            raise self.error(where, f"must be a name or a non-empty list of names, got {value!r}")
        out = tuple(self.name(v, f"{where}[{i}]") for i, v in enumerate(value))
        dup = sorted({n for n in out if out.count(n) > 1})
        if dup:
            raise self.error(where, f"duplicate name(s) {dup}")
        return out

    def table(self, value, where: str, allowed: tuple[str, ...]) -> dict:
        if not isinstance(value, dict):
            raise self.error(where, f"must be a table, got {value!r}")
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            raise self.error(where, f"unknown key(s) {unknown}; allowed: {', '.join(allowed)}")
        return value


def _unique_plant_names(reader: _Reader, entries: dict, section: str) -> None:
    seen: dict[str, str] = {}
    for name, entry in entries.items():
        if entry.plant in seen:
            raise reader.error(f"[{section}]", f"plant name {entry.plant!r} used for both {seen[entry.plant]!r} "
                                               f"and {name!r}")
        seen[entry.plant] = name


def load_plant_map(path: str | os.PathLike) -> PlantMap:
    """Read and validate a plant map TOML file (format in the module docstring).

    Raises:
        ValueError: missing file, bad TOML, unknown key, wrong type, non-finite number, sign
            not +-1, gear <= 0, duplicate names; the message names the file and the entry.
    """
    path = os.fspath(path)
    rd = _Reader(path)
    if not os.path.isfile(path):
        raise ValueError(f"plant map {path}: no such file")
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"plant map {path}: not valid TOML: {exc}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"plant map {path}: cannot read: {exc}") from exc
    rd.table(raw, "top level", _TOP_KEYS)
    if "base_body" not in raw:
        raise rd.error("top level", "missing 'base_body' (the plant's floating base body)")
    base_body = rd.name(raw["base_body"], "base_body")

    xyz, rpy = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    if "base_offset" in raw:
        off = rd.table(raw["base_offset"], "[base_offset]", ("xyz", "rpy"))
        if "xyz" in off:
            xyz = rd.vector3(off["xyz"], "base_offset.xyz")
        if "rpy" in off:
            rpy = rd.vector3(off["rpy"], "base_offset.rpy")

    floor = rd.names(raw["floor"], "floor") if "floor" in raw else None

    joints: dict[str, JointMap] = {}
    for name, entry in rd.table(raw.get("joints", {}), "[joints]", tuple(raw.get("joints", {}))).items():
        where = f"joints.{name}"
        if isinstance(entry, str):
            joints[name] = JointMap(rd.name(entry, where))
            continue
        e = rd.table(entry, where, ("plant", "sign", "offset", "estimate"))
        if "plant" not in e:
            raise rd.error(where, "missing 'plant' (the plant joint name)")
        sign = rd.number(e.get("sign", 1), f"{where}.sign")
        if sign not in (1.0, -1.0):
            raise rd.error(f"{where}.sign", f"must be +1 or -1, got {e['sign']!r}")
        estimate = e.get("estimate", False)
        if not isinstance(estimate, bool):
            raise rd.error(f"{where}.estimate", f"must be true or false, got {estimate!r}")
        joints[name] = JointMap(rd.name(e["plant"], f"{where}.plant"), sign,
                                rd.number(e.get("offset", 0.0), f"{where}.offset"), estimate)
    if not joints:
        raise rd.error("[joints]", "missing or empty: map at least the actuated and spring joints")
    _unique_plant_names(rd, joints, "joints")

    actuators: dict[str, ActuatorMap] = {}
    for name, entry in rd.table(raw.get("actuators", {}), "[actuators]", tuple(raw.get("actuators", {}))).items():
        where = f"actuators.{name}"
        if isinstance(entry, str):
            actuators[name] = ActuatorMap(rd.name(entry, where))
            continue
        e = rd.table(entry, where, ("plant", "gear"))
        if "plant" not in e:
            raise rd.error(where, "missing 'plant' (the plant actuator name)")
        gear = None
        if "gear" in e:
            gear = rd.number(e["gear"], f"{where}.gear")
            if gear <= 0:
                raise rd.error(f"{where}.gear", f"must be > 0, got {gear}")
        actuators[name] = ActuatorMap(rd.name(e["plant"], f"{where}.plant"), gear)
    _unique_plant_names(rd, actuators, "actuators")

    contacts: dict[str, tuple[str, ...]] = {}
    contact_bodies: dict[str, tuple[str, ...]] = {}
    for name, entry in rd.table(raw.get("contacts", {}), "[contacts]", tuple(raw.get("contacts", {}))).items():
        where = f"contacts.{name}"
        if isinstance(entry, dict):
            e = rd.table(entry, where, ("body", "geoms"))
            if not e:
                raise rd.error(where, "needs 'body' (plant bodies whose collision geoms touch the floor) or 'geoms'")
            if "body" in e:
                contact_bodies[name] = rd.names(e["body"], f"{where}.body")
            if "geoms" in e:
                contacts[name] = rd.names(e["geoms"], f"{where}.geoms")
        else:
            contacts[name] = rd.names(entry, where)
    if floor is not None:
        owner = {g for gs in contacts.values() for g in gs}
        clash = sorted(set(floor) & owner)
        if clash:
            raise rd.error("floor", f"geom(s) {clash} are also robot contact geoms")

    tolerance: dict[str, float] = {}
    skip_bodies: tuple[str, ...] = ()
    if "check" in raw:
        from .plant_fit import FitTolerance   # the field names (plant_fit imports no engine)

        allowed = tuple(f.name for f in fields(FitTolerance)) + ("skip_bodies",)
        for key, value in rd.table(raw["check"], "[check]", allowed).items():
            if key == "skip_bodies":
                skip_bodies = rd.names(value, "check.skip_bodies")
                continue
            x = rd.number(value, f"check.{key}")
            if x <= 0:
                raise rd.error(f"check.{key}", f"must be > 0, got {value!r}")
            tolerance[key] = x

    loops: list[LoopMap] = []
    for name, entry in rd.table(raw.get("loops", {}), "[loops]", tuple(raw.get("loops", {}))).items():
        where = f"loops.{name}"
        e = rd.table(entry, where, ("body1", "point1", "body2", "point2"))
        missing = [k for k in ("body1", "point1", "body2", "point2") if k not in e]
        if missing:
            raise rd.error(where, f"missing {missing} (a loop is point1 on body1 = point2 on body2)")
        loops.append(LoopMap(name, rd.name(e["body1"], f"{where}.body1"), rd.vector3(e["point1"], f"{where}.point1"),
                             rd.name(e["body2"], f"{where}.body2"), rd.vector3(e["point2"], f"{where}.point2")))
    return PlantMap(base_body=base_body, joints=joints, actuators=actuators, contacts=contacts,
                    base_offset_xyz=xyz, base_offset_rpy=rpy, floor=floor, contact_bodies=contact_bodies,
                    tolerance=tolerance, skip_bodies=skip_bodies, loops=tuple(loops), source=path)
