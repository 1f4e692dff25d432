"""Emit a URDF (for PyBullet and Pinocchio) from a RobotDescription.

URDF has no loop closures: they are returned separately by the robot model and added as
point-to-point constraints by the engine. Unlimited revolute joints get limits of +-pi
(a URDF ``continuous`` joint would become a 2-coordinate joint in Pinocchio).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np

from . import spatial
from .description import Geometry, RobotDescription


def _fmt(x) -> str:
    return " ".join(f"{float(v):.10g}" for v in np.atleast_1d(x))


def _origin(parent: ET.Element, t: np.ndarray) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(t[:3, 3]), rpy=_fmt(spatial.matrix_to_rpy(t[:3, :3])))


def _shape(parent: ET.Element, g: Geometry) -> None:
    geo = ET.SubElement(parent, "geometry")
    if g.kind == "mesh":
        ET.SubElement(geo, "mesh", filename=g.mesh)
    elif g.kind == "sphere":
        ET.SubElement(geo, "sphere", radius=_fmt(g.size[0]))
    elif g.kind == "box":
        ET.SubElement(geo, "box", size=_fmt(g.size))
    elif g.kind == "cylinder":
        ET.SubElement(geo, "cylinder", radius=_fmt(g.size[0]), length=_fmt(g.size[1]))


def to_urdf(desc: RobotDescription) -> str:
    """URDF text of the robot tree (root link floating), with foot collision spheres."""
    root = ET.Element("robot", name=desc.name)
    contacts_by_body: dict[str, list] = {}
    for c in desc.contacts:
        contacts_by_body.setdefault(c.body, []).append(c)
    for b in desc.bodies:
        link = ET.SubElement(root, "link", name=b.name)
        ine = ET.SubElement(link, "inertial")
        ET.SubElement(ine, "origin", xyz=_fmt(b.inertial.com), rpy="0 0 0")
        ET.SubElement(ine, "mass", value=f"{b.inertial.mass:.10g}")
        I = b.inertial.inertia
        ET.SubElement(ine, "inertia", ixx=f"{I[0, 0]:.10g}", ixy=f"{I[0, 1]:.10g}", ixz=f"{I[0, 2]:.10g}",
                      iyy=f"{I[1, 1]:.10g}", iyz=f"{I[1, 2]:.10g}", izz=f"{I[2, 2]:.10g}")
        for g in b.visuals:
            vis = ET.SubElement(link, "visual")
            _origin(vis, g.placement)
            _shape(vis, g)
        for g in b.collisions:
            col = ET.SubElement(link, "collision")
            _origin(col, g.placement)
            _shape(col, g)
        for c in contacts_by_body.get(b.name, []):
            col = ET.SubElement(link, "collision", name=c.name)
            _origin(col, spatial.make_transform(pos=c.point + c.radius * c.up))
            _shape(col, Geometry("sphere", np.eye(4), size=np.array([c.radius])))
        if b.parent is None:
            continue
        j = b.joint
        kind = "fixed" if j.kind == "fixed" else "revolute"
        je = ET.SubElement(root, "joint", name=j.name, type=kind)
        ET.SubElement(je, "parent", link=b.parent)
        ET.SubElement(je, "child", link=b.name)
        _origin(je, b.placement)
        if kind == "revolute":
            ET.SubElement(je, "axis", xyz=_fmt(j.axis))
            lo = -np.pi if j.lower is None else j.lower
            hi = np.pi if j.upper is None else j.upper
            effort = next((a.joint_limit for a in desc.actuators if a.joint == j.name), 0.0)
            ET.SubElement(je, "limit", lower=_fmt(lo), upper=_fmt(hi), effort=_fmt(effort), velocity="100")
            ET.SubElement(je, "dynamics", damping=_fmt(j.damping), friction=_fmt(j.frictionloss))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
