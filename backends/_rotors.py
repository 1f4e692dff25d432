"""Motor rotors for engines without armature (PyBullet).

MuJoCo models a geared motor's rotor inertia as *armature*: ``a = I_rotor * gear^2`` added to
the diagonal of the joint-space mass matrix, nothing else. PyBullet has no such term. Its
mechanical counterpart is a rotor body: a disc hinged on the joint's parent link, geared to the
joint (``qdot_rotor = ratio * qdot_joint``) by a ``JOINT_GEAR`` constraint. A disc of axial
inertia ``a / ratio^2`` adds ``a`` to the joint's diagonal, and also couples the joint with the
parent's rotation by ``a / ratio`` (the rotor's gyroscopic reaction, which MuJoCo leaves out:
measured, it turns a floating robot's pelvis 3 mrad away from MuJoCo's in 0.1 s).

So each motor gets a *counter-rotating pair* of discs, ``ratio = +gear`` and ``-gear``, of
axial inertia ``a / (2 gear^2)`` each: the diagonal gets exactly ``a`` and the couplings cancel,
which is MuJoCo's armature up to the discs' own inertia on the parent link (``a / gear^2``,
below 4e-4 kg m^2 for Cassie).

:func:`urdf_with_rotors` writes such a URDF next to nothing of the robot package: the file
goes into ``<robots.cache_root()>/backends/`` under a hash of its content.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

#: Mass given to each rotor body, kg (Bullet needs a positive mass; the rotor's real mass is
#: already inside the parent link, so this is kept negligible: 20 rotor discs add 2 g).
ROTOR_MASS = 1e-4


@dataclass(frozen=True)
class Rotor:
    """One rotor disc: ``link``/``joint`` names added to the URDF for actuated ``driven`` joint.

    Attributes:
        driven: the actuated joint's name.
        joint: the rotor hinge's name (``<driven>-rotor-a`` or ``-b``).
        link: the rotor link's name.
        parent: the link the rotor is hinged on (the driven joint's parent link).
        ratio: ``qdot_rotor = ratio * qdot_driven`` (``+gear`` or ``-gear``).
        inertia: disc inertia about its axis, ``armature / (2 gear^2)``, kg m^2.
    """

    driven: str
    joint: str
    link: str
    parent: str
    ratio: float
    inertia: float


def _vec(text: str | None, default: str) -> np.ndarray:
    return np.array([float(x) for x in (text or default).split()])


def _add_rotor(root: ET.Element, rotor: Rotor, inertia: np.ndarray, axis: np.ndarray, xyz: str, rpy: str) -> None:
    """Append a rotor's link (inertia (3, 3) about its centre, on the hinge axis) and hinge to a URDF tree."""
    link = ET.SubElement(root, "link", name=rotor.link)
    ine = ET.SubElement(link, "inertial")
    ET.SubElement(ine, "origin", xyz="0 0 0", rpy="0 0 0")
    ET.SubElement(ine, "mass", value=f"{ROTOR_MASS:.10g}")
    ET.SubElement(ine, "inertia", ixx=f"{inertia[0, 0]:.12g}", ixy=f"{inertia[0, 1]:.12g}",
                  ixz=f"{inertia[0, 2]:.12g}", iyy=f"{inertia[1, 1]:.12g}", iyz=f"{inertia[1, 2]:.12g}",
                  izz=f"{inertia[2, 2]:.12g}")
    rj = ET.SubElement(root, "joint", name=rotor.joint, type="continuous")  # continuous: no limit rows
    ET.SubElement(rj, "parent", link=rotor.parent)
    ET.SubElement(rj, "child", link=rotor.link)
    ET.SubElement(rj, "origin", xyz=xyz, rpy=rpy)
    ET.SubElement(rj, "axis", xyz=" ".join(f"{x:.12g}" for x in axis))
    ET.SubElement(rj, "limit", effort="0", velocity="1e6")
    ET.SubElement(rj, "dynamics", damping="0", friction="0")


def urdf_with_rotors(urdf_path: str, drives: list[tuple[str, float, float]], out_dir: str) -> tuple[str, list[Rotor]]:
    """Copy of a URDF with a counter-rotating rotor pair per ``(joint, gear, armature)`` in ``drives``.

    Args:
        urdf_path: source URDF.
        drives: (actuated joint name, gear ratio, armature kg m^2); zero armature is skipped.
        out_dir: folder for the generated file (created).

    Returns:
        Path of the generated URDF (named by a hash of its content) and the rotors added.
    """
    root = ET.parse(urdf_path).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    rotors: list[Rotor] = []
    for name, gear, armature in drives:
        if armature <= 0:
            continue
        if gear <= 0:
            raise ValueError(f"joint {name!r}: gear must be > 0, got {gear}")
        if name not in joints:
            raise ValueError(f"{urdf_path}: no joint {name!r} to put a rotor on")
        je = joints[name]
        axis = _vec(je.find("axis").get("xyz") if je.find("axis") is not None else None, "1 0 0")
        axis /= np.linalg.norm(axis)
        origin = je.find("origin")
        xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
        rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
        inertia_axis = armature / (2.0 * gear**2)
        inertia = inertia_axis * np.outer(axis, axis) + 0.5 * inertia_axis * (np.eye(3) - np.outer(axis, axis))
        for suffix, ratio in (("a", float(gear)), ("b", -float(gear))):
            rotor = Rotor(name, f"{name}-rotor-{suffix}", f"{name}-rotor-{suffix}-link", je.find("parent").get("link"),
                          ratio, float(inertia_axis))
            _add_rotor(root, rotor, inertia, axis, xyz, rpy)
            rotors.append(rotor)
    ET.indent(root)  # one element a line: PyBullet's XML reader fails on very long lines (G1: 58 rotors)
    text = ET.tostring(root, encoding="unicode")
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{os.path.splitext(os.path.basename(urdf_path))[0]}-rotors-{key}.urdf")
    if not _holds(path, text):  # missing, or damaged (truncated): written again
        tmp = f"{path}.tmp{os.getpid()}"
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    return path, rotors


def _holds(path: str, text: str) -> bool:
    """Whether the file at ``path`` holds exactly ``text``."""
    try:
        with open(path) as fh:
            return fh.read() == text
    except (OSError, UnicodeDecodeError):
        return False
