"""Emit an MJCF model (for MuJoCo, and for Pinocchio's MJCF parser) from a RobotDescription."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np

from . import spatial
from .description import Geometry, RobotDescription

#: ``solref`` of the loop-closure equalities: stiff enough that loops stay closed < 1 mm.
LOOP_SOLREF = "0.002 1"


def _fmt(x) -> str:
    return " ".join(f"{float(v):.10g}" for v in np.atleast_1d(x))


def _geom_attrs(g: Geometry) -> dict[str, str]:
    a = {"pos": _fmt(g.placement[:3, 3]), "quat": _fmt(spatial.matrix_to_quat_wxyz(g.placement[:3, :3])),
         "rgba": _fmt(g.rgba)}
    if g.kind == "sphere":
        a.update(type="sphere", size=_fmt(g.size[:1]))
    elif g.kind == "box":
        a.update(type="box", size=_fmt(np.asarray(g.size) / 2))
    elif g.kind == "cylinder":
        a.update(type="cylinder", size=_fmt([g.size[0], g.size[1] / 2]))
    else:
        raise ValueError(f"unsupported geometry kind {g.kind!r}")
    return a


def keyframe_qpos(desc: RobotDescription) -> np.ndarray:
    """MuJoCo qpos (nq,) of the standing keyframe: ``[x y z qw qx qy qz, joints...]``."""
    bp = desc.base_pose
    q = [*bp[:3], bp[6], bp[3], bp[4], bp[5]]
    q += [desc.keyframe.get(j.name, 0.0) for j in desc.joints]
    return np.asarray(q)


def limb_of(desc: RobotDescription) -> dict[str, str]:
    """Body name -> foot (limb) whose subtree of the root holds it; bodies of no limb are left out.

    A limb is a child subtree of the root body that carries contact points of one foot.
    """
    top: dict[str, str] = {}
    for b in desc.bodies:
        if b.parent is None:
            continue
        top[b.name] = b.name if b.parent == desc.root.name else top[b.parent]
    foot_of_top = {top[c.body]: c.foot for c in desc.contacts if c.body in top}
    return {name: foot_of_top[t] for name, t in top.items() if t in foot_of_top}


def to_mjcf(desc: RobotDescription, timestep: float = 0.0005, floor_tilt: float = 0.0,
            floor_axis: str = "y", plant=None) -> str:
    """MJCF text of the robot with a floor, motors, loop equalities and a ``stand`` keyframe.

    Visual meshes are in group 1 and never collide; collision spheres (group 3) collide with
    the floor only. The floor is tilted by ``floor_tilt`` rad about the world ``floor_axis``.

    ``plant`` (a :class:`robots.randomize.PlantDraw`, optional) sets the engine-level model
    error: loop-equality ``solref``, contact ``solref``/``solimp``, friction cone and
    ``impratio``, and leg-leg collisions (each limb's shells and contact spheres collide with
    the other limbs').
    """
    root = ET.Element("mujoco", model=desc.name)
    ET.SubElement(root, "compiler", angle="radian", autolimits="true", boundmass="1e-6", boundinertia="1e-10")
    # elliptic friction cones with impratio 10: MuJoCo's defaults (pyramidal, 1) let a loaded
    # foot creep sideways at ~0.1 m/s at 60 % of the friction limit
    cone = getattr(plant, "cone", None) or "elliptic"
    impratio = getattr(plant, "impratio", None) or 10.0
    ET.SubElement(root, "option", timestep=f"{timestep:g}", integrator="implicitfast", cone=cone,
                  impratio=f"{impratio:g}")
    contact_soft = {}
    if plant is not None and plant.contact_solref is not None:
        contact_soft = {"solref": _fmt(plant.contact_solref),
                        "solimp": _fmt([plant.contact_solimp0, 0.95, 0.001, 0.5, 2])}
    loop_solref = LOOP_SOLREF if plant is None or plant.loop_timeconst is None else f"{plant.loop_timeconst:g} 1"
    # collision bits: 1 = the floor; with self collision, limb i's geoms carry bit 2**(i+1)
    # and collide with (conaffinity) every other limb's bit
    limbs = limb_of(desc) if plant is not None and plant.self_collision else {}
    feet = sorted(set(limbs.values()))
    limb_bits = {f: 2 << i for i, f in enumerate(feet)}

    def collision_bits(body: str) -> dict[str, str]:
        foot = limbs.get(body)
        if foot is None:
            return {"contype": "1", "conaffinity": "0"}
        others = sum(bit for f, bit in limb_bits.items() if f != foot)
        return {"contype": str(1 | limb_bits[foot]), "conaffinity": str(others)}
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "geom", contype="0", conaffinity="0", friction=f"{desc.friction:g} 0.005 0.0001")
    asset = ET.SubElement(root, "asset")
    meshes: dict[str, str] = {}
    for b in desc.bodies:
        for g in b.visuals:
            if g.kind == "mesh" and g.mesh not in meshes:
                meshes[g.mesh] = os.path.splitext(os.path.basename(g.mesh))[0]
                ET.SubElement(asset, "mesh", name=meshes[g.mesh], file=g.mesh)
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", rgb1=".2 .3 .4", rgb2=".1 .2 .3",
                  width="512", height="512")
    ET.SubElement(asset, "material", name="grid", texture="grid", texrepeat="8 8", reflectance="0.1")

    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", pos="0 0 4", dir="0 0 -1", directional="true")
    axis = {"x": [1, 0, 0], "y": [0, 1, 0]}[floor_axis]
    floor_quat = [np.cos(floor_tilt / 2), *(np.sin(floor_tilt / 2) * np.asarray(axis))]
    ET.SubElement(world, "geom", name="floor", type="plane", size="0 0 0.05", material="grid",
                  quat=_fmt(floor_quat), contype="0", conaffinity="1", condim="3")

    elements: dict[str, ET.Element] = {}
    for b in desc.bodies:
        parent_el = world if b.parent is None else elements[b.parent]
        el = ET.SubElement(parent_el, "body", name=b.name, pos=_fmt(b.placement[:3, 3]),
                           quat=_fmt(spatial.matrix_to_quat_wxyz(b.placement[:3, :3])))
        if b.parent is None:
            el.set("pos", _fmt(desc.base_pose[:3]))
            bp = desc.base_pose
            el.set("quat", _fmt([bp[6], bp[3], bp[4], bp[5]]))
        elements[b.name] = el
        i = b.inertial
        I = i.inertia
        ET.SubElement(el, "inertial", pos=_fmt(i.com), mass=f"{i.mass:.10g}",
                      fullinertia=_fmt([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]))
        j = b.joint
        if j.kind == "free":
            ET.SubElement(el, "freejoint", name=j.name)
        elif j.kind == "revolute":
            ja = {"name": j.name, "type": "hinge", "axis": _fmt(j.axis), "pos": "0 0 0"}
            if j.lower is not None and j.upper is not None:
                ja["range"] = _fmt([j.lower, j.upper])
            if j.damping:
                ja["damping"] = f"{j.damping:g}"
            if j.armature:
                ja["armature"] = f"{j.armature:g}"
            if j.stiffness:
                ja.update(stiffness=f"{j.stiffness:g}", springref=f"{j.spring_ref:g}")
            if j.frictionloss:
                ja["frictionloss"] = f"{j.frictionloss:g}"
            ET.SubElement(el, "joint", **ja)
        for k, g in enumerate(b.visuals):
            if g.kind == "mesh":
                ET.SubElement(el, "geom", type="mesh", mesh=meshes[g.mesh], group="1", mass="0",
                              pos=_fmt(g.placement[:3, 3]),
                              quat=_fmt(spatial.matrix_to_quat_wxyz(g.placement[:3, :3])), rgba=_fmt(g.rgba))
            else:
                ET.SubElement(el, "geom", group="1", mass="0", **_geom_attrs(g))
        for g in b.collisions:  # body shells: collide with the floor (and other limbs if asked)
            ET.SubElement(el, "geom", group="2", mass="0", condim="3", **collision_bits(b.name), **_geom_attrs(g))
    for c in desc.contacts:
        center = c.point + c.radius * c.up
        ET.SubElement(elements[c.body], "geom", name=c.name, type="sphere", size=f"{c.radius:g}",
                      pos=_fmt(center), group="3", mass="0", condim="3", rgba="0.9 0.2 0.2 1",
                      **collision_bits(c.body), **contact_soft)

    if desc.loops:
        eq = ET.SubElement(root, "equality")
        for lc in desc.loops:
            ET.SubElement(eq, "connect", name=lc.name, body1=lc.body1, body2=lc.body2, anchor=_fmt(lc.point1),
                          solref=loop_solref)
    if desc.actuators:
        act = ET.SubElement(root, "actuator")
        for a in desc.actuators:
            ET.SubElement(act, "motor", name=a.name, joint=a.joint, gear=f"{a.gear:g}",
                          ctrlrange=_fmt([-a.motor_limit, a.motor_limit]))
    kf = ET.SubElement(root, "keyframe")
    ET.SubElement(kf, "key", name="stand", qpos=_fmt(keyframe_qpos(desc)))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode")
