"""A small URDF reader: links, joints, inertials, meshes -> RobotDescription.

The counterpart of :mod:`robots.sdf` for URDF sources. URDF already uses the frame
convention of :class:`~robots.description.RobotDescription` (a link frame sits on its parent
joint; inertials, visuals and collisions are given in the link frame), so the conversion is
mostly a re-ordering into a depth-first tree:

* ``revolute`` joints keep their limits, ``continuous`` joints become unlimited revolute
  joints, ``fixed`` joints become fixed bodies (the MJCF emitter writes a body without a
  joint, Pinocchio merges it into its parent, PyBullet keeps a fixed link);
* massless links (no ``<inertial>`` or zero mass, e.g. sensor frames) attached by a fixed
  joint are removed: their children, visuals and collisions move to the parent body and
  their placement is reported by :func:`massless_frames`;
* ``<dynamics damping>`` is kept, ``friction`` is ignored; ``<limit effort>`` is kept on the
  :class:`UrdfJoint` (the description has no per-joint effort: it goes into the actuators);
* mesh file names (``package://``, ``file://`` or relative) are resolved by file name in
  ``mesh_dir``; collision meshes are skipped unless asked for (the MJCF emitter supports
  collision primitives only).

Prismatic, planar and floating joints are not supported (ValueError).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field

import numpy as np

from . import spatial
from .description import Body, Geometry, Inertial, Joint, RobotDescription

DEFAULT_RGBA = np.array([0.6, 0.6, 0.6, 1.0])


@dataclass
class UrdfLink:
    name: str
    inertial: Inertial | None  # in the link frame; None: massless link
    visuals: list[Geometry] = field(default_factory=list)  # in the link frame
    collisions: list[Geometry] = field(default_factory=list)


@dataclass
class UrdfJoint:
    name: str
    kind: str  # "revolute", "continuous", "fixed", ...
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) child link frame in the parent link frame
    axis: np.ndarray  # (3,) unit, in the child link frame
    lower: float | None
    upper: float | None
    effort: float | None
    velocity: float | None
    damping: float


@dataclass
class UrdfModel:
    name: str
    links: dict[str, UrdfLink]
    joints: dict[str, UrdfJoint]  # file order

    @property
    def root(self) -> str:
        """The only link that is no joint's child."""
        children = {j.child for j in self.joints.values()}
        roots = [n for n in self.links if n not in children]
        if len(roots) != 1:
            raise ValueError(f"URDF {self.name!r} must have exactly one root link, found {roots}")
        return roots[0]

    @property
    def total_mass(self) -> float:
        return float(sum(link.inertial.mass for link in self.links.values() if link.inertial is not None))


def _floats(text: str | None, n: int, default: float = 0.0) -> np.ndarray:
    if text is None or not text.strip():
        return np.full(n, default)
    vals = np.array([float(x) for x in text.split()])
    if vals.shape != (n,):
        raise ValueError(f"URDF attribute expects {n} numbers, got {text!r}")
    return vals


def _origin(el: ET.Element | None) -> np.ndarray:
    """Transform (4, 4) of an ``<origin xyz rpy>`` element (identity when absent)."""
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.eye(4)
    return spatial.make_transform(spatial.rpy_to_matrix(_floats(o.get("rpy"), 3)), _floats(o.get("xyz"), 3))


def resolve_mesh(filename: str, urdf_dir: str, mesh_dir: str | list[str] | None) -> str:
    """Absolute path of a URDF mesh file name.

    With ``mesh_dir`` (a folder or a list of folders) every name is resolved by file name in
    it (the first folder holding the file wins). Otherwise ``file://`` names are absolute,
    relative names are relative to the URDF, and ``package://pkg/sub/file`` names are looked
    for as ``pkg/sub/file``, ``sub/file``... under the URDF's folder and its three parents.
    """
    name = filename.strip()
    if mesh_dir is not None:
        dirs = [mesh_dir] if isinstance(mesh_dir, str) else list(mesh_dir)
        candidates = [os.path.join(d, os.path.basename(name)) for d in dirs]
        path = next((c for c in candidates if os.path.isfile(c)), candidates[0] if candidates else name)
    elif name.startswith("file://"):
        path = name[len("file://"):]
    elif name.startswith("package://"):
        parts = [x for x in name[len("package://"):].split("/") if x]
        roots = [urdf_dir]
        for _ in range(3):
            roots.append(os.path.dirname(roots[-1]))
        found = [os.path.join(r, *parts[k:]) for k in range(len(parts)) for r in roots]
        path = next((f for f in found if os.path.isfile(f)), None)
        if path is None:
            raise FileNotFoundError(f"mesh {name!r} not found near {urdf_dir}; give the mesh folder(s)")
    else:
        path = os.path.join(urdf_dir, name)
    path = os.path.abspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"mesh {name!r} not found (looked for {path})")
    return path


def _geometry(el: ET.Element, materials: dict[str, np.ndarray], urdf_dir: str, mesh_dir: str | list[str] | None,
              meshes: bool) -> Geometry | None:
    g = el.find("geometry")
    if g is None:
        return None
    rgba = DEFAULT_RGBA.copy()
    mat = el.find("material")
    if mat is not None:
        color = mat.find("color")
        if color is not None:
            rgba = _floats(color.get("rgba"), 4)
        elif mat.get("name") in materials:
            rgba = materials[mat.get("name")].copy()
    pose = _origin(el)
    if (m := g.find("mesh")) is not None:
        if not meshes:
            return None
        scale = _floats(m.get("scale"), 3, 1.0)
        if not np.allclose(scale, 1.0):
            raise ValueError(f"mesh {m.get('filename')!r}: scaled meshes are not supported (scale {scale})")
        return Geometry("mesh", pose, mesh=resolve_mesh(m.get("filename"), urdf_dir, mesh_dir), rgba=rgba)
    if (s := g.find("sphere")) is not None:
        return Geometry("sphere", pose, size=np.array([float(s.get("radius"))]), rgba=rgba)
    if (c := g.find("cylinder")) is not None:
        return Geometry("cylinder", pose, size=np.array([float(c.get("radius")), float(c.get("length"))]),
                        rgba=rgba)
    if (b := g.find("box")) is not None:
        return Geometry("box", pose, size=_floats(b.get("size"), 3), rgba=rgba)
    return None


def _inertial(el: ET.Element | None) -> Inertial | None:
    if el is None:
        return None
    mass_el = el.find("mass")
    mass = float(mass_el.get("value")) if mass_el is not None else 0.0
    if mass <= 0:
        return None
    t = _origin(el)
    ie = el.find("inertia")
    get = (lambda k: float(ie.get(k, 0.0))) if ie is not None else (lambda k: 0.0)
    ixx, iyy, izz, ixy, ixz, iyz = (get(k) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    rot = t[:3, :3]
    return Inertial(mass, t[:3, 3].copy(), rot @ inertia @ rot.T)


def _opt_float(el: ET.Element | None, attr: str) -> float | None:
    if el is None or el.get(attr) is None:
        return None
    return float(el.get(attr))


def read_urdf(path: str, mesh_dir: str | list[str] | None = None, collision_meshes: bool = False) -> UrdfModel:
    """Parse a URDF file.

    Args:
        path: URDF file.
        mesh_dir: folder (or folders) in which mesh file names (``package://.../name.stl``) are
            resolved by file name; ``None``: relative to the URDF (see :func:`resolve_mesh`).
        collision_meshes: keep ``<collision>`` meshes (default: primitives only).
    """
    if not os.path.isfile(path):
        raise FileNotFoundError(f"URDF file not found: {path}")
    root = ET.parse(path).getroot()
    if root.tag != "robot":
        raise ValueError(f"{path}: root element is <{root.tag}>, expected <robot>")
    urdf_dir = os.path.dirname(os.path.abspath(path))
    materials = {m.get("name"): _floats(c.get("rgba"), 4) for m in root.findall("material")
                 if (c := m.find("color")) is not None}
    links: dict[str, UrdfLink] = {}
    for el in root.findall("link"):
        name = el.get("name")
        if name in links:
            raise ValueError(f"{path}: duplicate link {name!r}")
        link = UrdfLink(name, _inertial(el.find("inertial")))
        link.visuals = [g for v in el.findall("visual")
                        if (g := _geometry(v, materials, urdf_dir, mesh_dir, True)) is not None]
        link.collisions = [g for v in el.findall("collision")
                           if (g := _geometry(v, materials, urdf_dir, mesh_dir, collision_meshes)) is not None]
        links[name] = link
    joints: dict[str, UrdfJoint] = {}
    for el in root.findall("joint"):
        name, kind = el.get("name"), el.get("type")
        if name in joints:
            raise ValueError(f"{path}: duplicate joint {name!r}")
        parent, child = el.find("parent").get("link"), el.find("child").get("link")
        for link in (parent, child):
            if link not in links:
                raise ValueError(f"{path}: joint {name!r} names unknown link {link!r}")
        ax = el.find("axis")
        axis = np.array([1.0, 0.0, 0.0]) if ax is None else _floats(ax.get("xyz"), 3)  # URDF default: x
        lim, dyn = el.find("limit"), el.find("dynamics")
        lower, upper = _opt_float(lim, "lower"), _opt_float(lim, "upper")
        if kind == "revolute":  # URDF defaults of a revolute limit are 0
            lower, upper = lower or 0.0, upper or 0.0
        joints[name] = UrdfJoint(name, kind, parent, child, _origin(el), axis / (np.linalg.norm(axis) or 1.0),
                                 lower, upper, _opt_float(lim, "effort"), _opt_float(lim, "velocity"),
                                 _opt_float(dyn, "damping") or 0.0)
    return UrdfModel(root.get("name"), links, joints)


def _children(urdf: UrdfModel) -> dict[str, list[UrdfJoint]]:
    out: dict[str, list[UrdfJoint]] = {}
    for j in urdf.joints.values():
        out.setdefault(j.parent, []).append(j)
    return out


def massless_frames(urdf: UrdfModel) -> dict[str, tuple[str, np.ndarray]]:
    """Massless fixed links removed by :func:`to_description`: name -> (body, placement (4, 4) in it)."""
    out: dict[str, tuple[str, np.ndarray]] = {}
    by_parent = _children(urdf)

    def visit(link: str, body: str, t_body_link: np.ndarray) -> None:
        for j in by_parent.get(link, []):
            t = t_body_link @ j.origin
            if j.kind == "fixed" and urdf.links[j.child].inertial is None:
                out[j.child] = (body, t)
                visit(j.child, body, t)
            else:
                visit(j.child, j.child, np.eye(4))

    visit(urdf.root, urdf.root, np.eye(4))
    return out


def to_description(urdf: UrdfModel, root: str | None = None) -> RobotDescription:
    """Build the tree (depth-first, children in file order) with a floating base at ``root``.

    Args:
        urdf: parsed URDF.
        root: floating-base link (default: the URDF root link, which it must be).
    """
    root = root or urdf.root
    if root != urdf.root:
        raise ValueError(f"root {root!r} is not the URDF root link {urdf.root!r}")
    if urdf.links[root].inertial is None:
        raise ValueError(f"root link {root!r} is massless; it cannot be a floating base")
    for j in urdf.joints.values():
        if j.kind not in ("revolute", "continuous", "fixed"):
            raise ValueError(f"joint {j.name!r} has unsupported type {j.kind!r}")
        if j.kind != "fixed" and urdf.links[j.child].inertial is None:
            raise ValueError(f"link {j.child!r} is massless but moves on joint {j.name!r}")
    by_parent = _children(urdf)
    bodies: list[Body] = []
    by_name: dict[str, Body] = {}

    def moved(g: Geometry, t: np.ndarray) -> Geometry:
        return Geometry(g.kind, t @ g.placement, g.mesh, None if g.size is None else g.size.copy(), g.rgba.copy())

    def visit(link_name: str, body: Body, t_body_link: np.ndarray) -> None:
        """Add the subtree of ``link_name`` (which sits at ``t_body_link`` in ``body``)."""
        for j in by_parent.get(link_name, []):
            child = urdf.links[j.child]
            t = t_body_link @ j.origin
            if j.kind == "fixed" and child.inertial is None:  # merge the massless link into body
                body.visuals += [moved(g, t) for g in child.visuals]
                body.collisions += [moved(g, t) for g in child.collisions]
                visit(child.name, body, t)
                continue
            if j.kind == "fixed":
                joint = Joint(j.name, "fixed")
            else:
                lo, hi = (None, None) if j.kind == "continuous" else (j.lower, j.upper)
                joint = Joint(j.name, "revolute", j.axis.copy(), lo, hi, j.damping)
            b = make_body(child, body.name, t, joint)
            visit(child.name, b, np.eye(4))

    def make_body(link: UrdfLink, parent: str | None, placement: np.ndarray, joint: Joint) -> Body:
        ine = Inertial(link.inertial.mass, link.inertial.com.copy(), link.inertial.inertia.copy())
        b = Body(link.name, parent, placement, joint, ine, [moved(g, np.eye(4)) for g in link.visuals],
                 [moved(g, np.eye(4)) for g in link.collisions])
        bodies.append(b)
        by_name[b.name] = b
        return b

    visit(root, make_body(urdf.links[root], None, np.eye(4), Joint("root", "free")), np.eye(4))
    reached = set(by_name) | set(massless_frames(urdf))
    if missing := set(urdf.links) - reached:
        raise ValueError(f"links not reachable from {root!r}: {sorted(missing)}")
    desc = RobotDescription(urdf.name, bodies, base_frame=root)
    desc.validate()
    return desc
