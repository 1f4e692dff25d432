"""A small SDFormat (1.6) reader: links, joints, inertials, meshes -> RobotDescription.

The pip ``pin`` wheel is built without SDFormat, so stepwise reads the SDF itself with
Gazebo semantics: link poses are given in the model frame (at zero joint angles), joint
poses in the child link frame, joint axes in the joint frame unless
``use_parent_model_frame`` is set (then in the model frame).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from . import spatial
from .description import Body, Geometry, Inertial, Joint, LoopClosure, RobotDescription


@dataclass
class SdfLink:
    name: str
    pose: np.ndarray  # (4, 4) in the model frame
    inertial: Inertial  # in the link frame
    visuals: list[Geometry] = field(default_factory=list)  # in the link frame
    collisions: list[Geometry] = field(default_factory=list)


@dataclass
class SdfJoint:
    name: str
    kind: str
    parent: str
    child: str
    pose: np.ndarray  # (4, 4) joint frame in the child link frame
    axis_model_frame: bool
    axis: np.ndarray
    lower: float | None
    upper: float | None
    damping: float
    stiffness: float
    spring_ref: float


@dataclass
class SdfModel:
    name: str
    links: dict[str, SdfLink]
    joints: dict[str, SdfJoint]


def _vec(el: ET.Element | None, n: int, default: float = 0.0) -> np.ndarray:
    if el is None or el.text is None or not el.text.strip():
        return np.full(n, default)
    vals = np.array([float(x) for x in el.text.split()])
    if vals.shape != (n,):
        raise ValueError(f"SDF element <{el.tag}> expects {n} numbers, got {el.text!r}")
    return vals


def _float(el: ET.Element | None, tag: str, default: float | None) -> float | None:
    child = el.find(tag) if el is not None else None
    return default if child is None or child.text is None else float(child.text)


def _geometry(el: ET.Element, mesh_dir: str | None) -> Geometry | None:
    pose = spatial.pose_to_transform(_vec(el.find("pose"), 6))
    g = el.find("geometry")
    if g is None:
        return None
    rgba = np.array([0.6, 0.6, 0.6, 1.0])
    mat = el.find("material/ambient")
    if mat is not None:
        rgba = _vec(mat, 4)
    if (m := g.find("mesh")) is not None:
        uri = m.find("uri").text.strip()
        fname = os.path.basename(uri)
        path = os.path.join(mesh_dir, fname) if mesh_dir else uri
        return Geometry("mesh", pose, mesh=path, rgba=rgba)
    if (s := g.find("sphere")) is not None:
        return Geometry("sphere", pose, size=np.array([_float(s, "radius", 0.0)]), rgba=rgba)
    if (c := g.find("cylinder")) is not None:
        return Geometry("cylinder", pose, size=np.array([_float(c, "radius", 0.0), _float(c, "length", 0.0)]),
                        rgba=rgba)
    if (b := g.find("box")) is not None:
        return Geometry("box", pose, size=_vec(b.find("size"), 3), rgba=rgba)
    return None


def read_sdf(path: str, mesh_dir: str | None = None) -> SdfModel:
    """Parse the first ``<model>`` of an SDF file.

    Args:
        path: SDF file.
        mesh_dir: folder in which ``model://.../name.stl`` mesh URIs are resolved by file name.
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"SDF file not found: {path}")
    root = ET.parse(path).getroot()
    model = root.find("model")
    if model is None:
        raise ValueError(f"{path}: no <model> element")
    links: dict[str, SdfLink] = {}
    joints: dict[str, SdfJoint] = {}
    for el in model.findall("link"):
        name = el.get("name")
        ine = el.find("inertial")
        t_link_in = spatial.pose_to_transform(_vec(ine.find("pose") if ine is not None else None, 6))
        mass = _float(ine, "mass", 0.0) or 0.0
        ie = ine.find("inertia") if ine is not None else None
        ixx, iyy, izz, ixy, ixz, iyz = (_float(ie, k, 0.0) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        rot = t_link_in[:3, :3]
        inertial = Inertial(mass, t_link_in[:3, 3].copy(), rot @ inertia @ rot.T)
        link = SdfLink(name, spatial.pose_to_transform(_vec(el.find("pose"), 6)), inertial)
        link.visuals = [g for v in el.findall("visual") if (g := _geometry(v, mesh_dir)) is not None]
        link.collisions = [g for v in el.findall("collision") if (g := _geometry(v, mesh_dir)) is not None]
        links[name] = link
    for el in model.findall("joint"):
        ax = el.find("axis")
        lim = ax.find("limit") if ax is not None else None
        dyn = ax.find("dynamics") if ax is not None else None
        use_model = ax is not None and (ax.findtext("use_parent_model_frame") or "0").strip() in ("1", "true")
        axis = _vec(ax.find("xyz") if ax is not None else None, 3)
        joints[el.get("name")] = SdfJoint(
            name=el.get("name"), kind=el.get("type"), parent=el.findtext("parent").strip(),
            child=el.findtext("child").strip(), pose=spatial.pose_to_transform(_vec(el.find("pose"), 6)),
            axis_model_frame=use_model, axis=axis / (np.linalg.norm(axis) or 1.0),
            lower=_float(lim, "lower", None), upper=_float(lim, "upper", None),
            damping=_float(dyn, "damping", 0.0) or 0.0, stiffness=_float(dyn, "spring_stiffness", 0.0) or 0.0,
            spring_ref=_float(dyn, "spring_reference", 0.0) or 0.0,
        )
    return SdfModel(model.get("name"), links, joints)


def joint_frame_in_model(sdf: SdfModel, joint: str) -> np.ndarray:
    """Pose (4, 4) of an SDF joint frame in the model frame at zero joint angles."""
    j = sdf.joints[joint]
    return sdf.links[j.child].pose @ j.pose


def to_description(sdf: SdfModel, root: str, loop_joints: tuple[str, ...] = ()) -> RobotDescription:
    """Build a tree rooted at ``root`` (floating base); ``loop_joints`` become loop closures.

    Every other joint must be revolute or fixed and point from parent to child away from the
    root. Body frames are placed on their parent joint frame (URDF convention).
    """
    for name in loop_joints:
        if name not in sdf.joints:
            raise ValueError(f"loop joint {name!r} not in the SDF")
    tree = [j for j in sdf.joints.values() if j.name not in loop_joints]
    by_parent: dict[str, list[SdfJoint]] = {}
    for j in tree:
        if j.kind not in ("revolute", "fixed"):
            raise ValueError(f"tree joint {j.name!r} has unsupported type {j.kind!r}")
        by_parent.setdefault(j.parent, []).append(j)

    frame_in_model: dict[str, np.ndarray] = {root: sdf.links[root].pose}
    bodies: list[Body] = []

    def make_body(link: SdfLink, t_model_body: np.ndarray, parent: str | None, joint: Joint) -> Body:
        t_body_link = spatial.inverse(t_model_body) @ link.pose
        rot = t_body_link[:3, :3]
        ine = Inertial(link.inertial.mass, spatial.transform_point(t_body_link, link.inertial.com),
                       rot @ link.inertial.inertia @ rot.T)
        placement = t_model_body if parent is None else spatial.inverse(frame_in_model[parent]) @ t_model_body
        vis = [Geometry(g.kind, t_body_link @ g.placement, g.mesh, g.size, g.rgba) for g in link.visuals]
        col = [Geometry(g.kind, t_body_link @ g.placement, g.mesh, g.size, g.rgba) for g in link.collisions]
        return Body(link.name, parent, placement, joint, ine, vis, col)

    # depth-first so that every subtree is contiguous (MJCF nesting order == list order)
    def visit(link_name: str, parent: str | None, joint: Joint) -> None:
        bodies.append(make_body(sdf.links[link_name], frame_in_model[link_name], parent, joint))
        for j in by_parent.get(link_name, []):
            t_model_body = sdf.links[j.child].pose @ j.pose
            frame_in_model[j.child] = t_model_body
            axis = t_model_body[:3, :3].T @ j.axis if j.axis_model_frame else j.axis
            visit(j.child, link_name, Joint(j.name, j.kind, axis, j.lower, j.upper, j.damping, 0.0,
                                            j.stiffness, j.spring_ref))

    visit(root, None, Joint("root", "free"))
    reached = {b.name for b in bodies}
    if missing := set(sdf.links) - reached:
        raise ValueError(f"links not reachable from {root!r}: {sorted(missing)}")

    loops = []
    for name in loop_joints:
        j = sdf.joints[name]
        p_model = spatial.transform_point(joint_frame_in_model(sdf, name), np.zeros(3))
        p1 = spatial.transform_point(spatial.inverse(frame_in_model[j.parent]), p_model)
        p2 = spatial.transform_point(spatial.inverse(frame_in_model[j.child]), p_model)
        loops.append(LoopClosure(name, j.parent, p1, j.child, p2))
    desc = RobotDescription(sdf.name, bodies, loops, base_frame=root)
    return desc


def insert_universal(desc: RobotDescription, body: str, second_axis: np.ndarray, suffix: str = "-u") -> None:
    """Turn the revolute joint of ``body`` into a universal joint (in place).

    A tiny dummy body takes the original hinge; ``body`` is re-attached to it by a second
    hinge about ``second_axis`` (3,) (in the body frame), through the same point.
    """
    idx = next(i for i, b in enumerate(desc.bodies) if b.name == body)
    b = desc.bodies[idx]
    if b.joint.kind != "revolute":
        raise ValueError(f"body {body!r}: only a revolute joint can become universal")
    dummy = Body(body + suffix, b.parent, b.placement, b.joint,
                 Inertial(1e-5, np.zeros(3), np.eye(3) * 1e-9))
    axis2 = np.asarray(second_axis, float)
    axis2 = axis2 - (axis2 @ b.joint.axis) * b.joint.axis
    b.joint = Joint(b.joint.name + suffix, "revolute", axis2 / np.linalg.norm(axis2), damping=b.joint.damping)
    b.parent = dummy.name
    b.placement = np.eye(4)
    desc.bodies.insert(idx, dummy)
