"""Plant files with the patterns of published robot models, made from stepwise's own MJCF.

Each pattern is a programmatic edit (ElementTree) of the generated ``cassie.xml``, so no
model file is copied into the tests. Names stay stepwise's (as in an independent model of
the same robot that follows the manufacturer's names), so the map is the identity:

* ``base``: ``"free"`` (as generated), ``"slides+ball"`` or ``"slides+hinges"`` on the pelvis;
* ``sole``: one unnamed capsule per foot instead of the named toe and heel spheres,
  ``sole_shorter`` (m) shorter than the toe-heel span (half at each end);
* ``rehang_rods``: the ``<side>-achilles-rod`` bodies get their frame at the hip end of the
  rod (stepwise's is at the heel end); the physics is unchanged;
* ``rod_longer`` (m): the achilles rods' loop anchors moved along the rod (a model difference
  the plant's loops must absorb at reset).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

RODS = ("left-achilles-rod", "right-achilles-rod")
#: links of the URDF plant that keep stepwise's names (compared in FK)
URDF_KEPT_LINKS = ("left-knee", "left-foot", "right-knee", "right-foot")


@dataclass(frozen=True)
class Pattern:
    """Which edits :func:`write_pattern_plant` applies (see the module docstring)."""

    base: str = "free"
    sole: bool = False
    sole_shorter: float = 0.0
    rehang_rods: bool = False
    rod_longer: float = 0.0


def _vec(text: str | None) -> np.ndarray:
    return np.array([float(x) for x in (text or "0 0 0").split()])


def _fmt(x) -> str:
    return " ".join(f"{float(v):.12g}" for v in np.atleast_1d(x))


def _base_joints(pelvis: ET.Element, base: str) -> None:
    free = pelvis.find("freejoint")
    at = list(pelvis).index(free)
    pelvis.remove(free)
    joints = [ET.Element("joint", name=f"base-{a}", type="slide", axis=ax) for a, ax in
              (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))]
    if base == "slides+ball":
        joints.append(ET.Element("joint", name="base-ball", type="ball"))
    elif base == "slides+hinges":
        joints += [ET.Element("joint", name=f"base-{a}", type="hinge", axis=ax) for a, ax in
                   (("roll", "1 0 0"), ("pitch", "0 1 0"), ("yaw", "0 0 1"))]
    else:
        raise ValueError(f"unknown base pattern {base!r}")
    for k, j in enumerate(joints):
        pelvis.insert(at + k, j)


def _sole(root: ET.Element, robot, shorter: float) -> None:
    by_foot: dict[str, list[str]] = {}
    for c in robot.contacts:
        by_foot.setdefault(c.body, []).append(c.name)
    for body in root.iter("body"):
        names = by_foot.get(body.get("name"))
        if not names:
            continue
        spheres = [g for g in body.findall("geom") if g.get("name") in names]
        a, b = (_vec(g.get("pos")) for g in spheres[:2])
        u = (b - a) / np.linalg.norm(b - a)
        a, b = a + 0.5 * shorter * u, b - 0.5 * shorter * u
        radius = spheres[0].get("size").split()[0]
        attrs = {k: v for k, v in spheres[0].attrib.items() if k not in ("name", "type", "size", "pos", "quat")}
        for g in spheres:
            body.remove(g)
        ET.SubElement(body, "geom", type="capsule", size=radius, fromto=_fmt(np.concatenate([a, b])), **attrs)


def _rods(root: ET.Element, rehang: bool, longer: float) -> None:
    anchors = {el.get("body1"): el for el in root.find("equality") if el.get("body1") in RODS}
    for body in root.iter("body"):
        name = body.get("name")
        if name not in RODS:
            continue
        eq = anchors[name]
        anchor = _vec(eq.get("anchor"))
        shift = anchor if rehang else np.zeros(3)          # new frame origin, in the old frame
        assert np.allclose(_vec(body.get("pos")), 0.0) and body.get("quat") in (None, "1 0 0 0")
        body.set("pos", _fmt(shift))
        for el in body:
            if el.tag in ("joint", "geom", "inertial", "site"):
                el.set("pos", _fmt(_vec(el.get("pos")) - shift))
        eq.set("anchor", _fmt(anchor - shift + longer * anchor / np.linalg.norm(anchor)))


def write_pattern_plant(robot, folder, pattern: Pattern, tag: str) -> str:
    """Write the patterned MJCF into folder as ``<tag>.xml``; return its path."""
    tree = ET.parse(robot.mjcf_path)
    root = tree.getroot()
    if pattern.base != "free":
        _base_joints(root.find("worldbody").find("body[@name='pelvis']"), pattern.base)
    if pattern.sole:
        _sole(root, robot, pattern.sole_shorter)
    if pattern.rehang_rods or pattern.rod_longer:
        _rods(root, pattern.rehang_rods, pattern.rod_longer)
    key = root.find("keyframe")
    if key is not None:
        root.remove(key)
    path = str(folder / f"{tag}.xml")
    tree.write(path)
    return path


def identity_map(robot, pattern: Pattern, check: dict | None = None, skip_rods: bool = True,
                 unmapped: tuple[str, ...] = ()) -> str:
    """The map TOML of a patterned plant: every joint by its own name but ``unmapped`` (the
    controller estimates those), contacts by body or by the named spheres, a ``[check]`` table
    with ``check`` and, with re-hung rods, ``skip_bodies``."""
    joints = [robot.model.names[j] for j in range(2, robot.model.njoints)]
    joints = [j for j in joints if j not in unmapped]
    lines = ['base_body = "pelvis"', 'floor = ["floor"]', "", "[joints]"]
    lines += [f'"{j}" = "{j}"' for j in joints]
    lines += ["", "[actuators]"]
    lines += [f'"{a.joint}" = "{a.name}"' for a in robot.description.actuators]
    lines += ["", "[contacts]"]
    for c in robot.contacts:
        lines.append(f'"{c.name}" = {{ body = "{c.body}" }}' if pattern.sole else f'"{c.name}" = ["{c.name}"]')
    table = dict(check or {})
    if pattern.rehang_rods and skip_rods:
        table["skip_bodies"] = list(RODS)
    if table:
        lines += ["", "[check]"]
        for k, v in table.items():
            lines.append(f"{k} = {v!r}" if not isinstance(v, list) else f"{k} = [{', '.join(repr(x) for x in v)}]")
    return "\n".join(lines).replace("'", '"') + "\n"


def write_urdf_plant(robot, folder, tag: str, flipped: tuple[str, ...] = ()) -> tuple[str, str]:
    """A URDF plant: stepwise's generated URDF with every joint and most links renamed (``P_<name>``;
    the feet and knees keep their names, for the FK comparison) and the axes of ``flipped`` joints
    negated, and its map (signs, ``[loops]`` from the robot's loop closures, contacts by link).
    Returns (URDF path, map path)."""
    tree = ET.parse(robot.urdf_path)
    root = tree.getroot()

    def link_name(name: str) -> str:
        return name if name in URDF_KEPT_LINKS else "P_" + name

    for link in root.findall("link"):
        link.set("name", link_name(link.get("name")))
    for joint in root.findall("joint"):
        name = joint.get("name")
        joint.set("name", "P_" + name)
        for tag_ in ("parent", "child"):
            joint.find(tag_).set("link", link_name(joint.find(tag_).get("link")))
        if name in flipped:
            joint.find("axis").set("xyz", _fmt(-_vec(joint.find("axis").get("xyz"))))
            lim = joint.find("limit")
            if lim is not None and lim.get("lower") is not None:
                lo, hi = float(lim.get("lower")), float(lim.get("upper"))
                lim.set("lower", _fmt(-hi))
                lim.set("upper", _fmt(-lo))
    urdf = str(folder / f"{tag}.urdf")
    tree.write(urdf)
    lines = ['base_body = "P_pelvis"', "", "[joints]"]
    for j in robot.actuated_joints + robot.spring_joints:
        lines.append(f'"{j}" = {{ plant = "P_{j}", sign = {-1 if j in flipped else 1} }}')
    for j in (j for j in robot.passive_joints if "crank-joint" in j):   # pins the foot four-bar's branch
        lines.append(f'"{j}" = {{ plant = "P_{j}", estimate = true }}')
    lines += ["", "[contacts]"]
    lines += [f'"{c.name}" = {{ body = "{link_name(c.body)}" }}' for c in robot.contacts]
    lines += ["", "[loops]"]
    for lc in robot.loops:
        p1, p2 = (", ".join(repr(float(x)) for x in p) for p in (lc.point1, lc.point2))
        lines.append(f'"{lc.name}" = {{ body1 = "{link_name(lc.body1)}", point1 = [{p1}], '
                     f'body2 = "{link_name(lc.body2)}", point2 = [{p2}] }}')
    toml = folder / f"{tag}.toml"
    toml.write_text("\n".join(lines) + "\n")
    return urdf, str(toml)
