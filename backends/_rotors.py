"""Motor rotors for engines without armature (PyBullet).

MuJoCo models a geared motor's rotor inertia as *armature*: ``a = I_rotor * gear^2`` added to
the diagonal of the joint-space mass matrix. PyBullet has no such term. The physical
counterpart is a rotor body: a disc with inertia ``a / gear^2`` about the joint axis, hinged
on the joint's parent link and geared to the joint (``qdot_rotor = gear * qdot_joint``) by a
``JOINT_GEAR`` constraint. Its kinetic energy adds ``a`` to the joint's diagonal, as MuJoCo's
armature does, plus the true rotor couplings with the parent link's rotation, which are
``gear`` times smaller (MuJoCo leaves them out).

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
#: already inside the parent link, so this is kept negligible: 10 rotors add 1 g).
ROTOR_MASS = 1e-4


@dataclass(frozen=True)
class Rotor:
    """One rotor: ``link``/``joint`` names added to the URDF for actuated ``driven`` joint.

    Attributes:
        driven: the actuated joint's name.
        joint: the rotor hinge's name (``<driven>-rotor``).
        link: the rotor link's name.
        parent: the link the rotor is hinged on (the driven joint's parent link).
        gear: gear ratio, ``qdot_rotor = gear * qdot_driven``.
        inertia: rotor inertia about its axis, ``armature / gear^2``, kg m^2.
    """

    driven: str
    joint: str
    link: str
    parent: str
    gear: float
    inertia: float


def _vec(text: str | None, default: str) -> np.ndarray:
    return np.array([float(x) for x in (text or default).split()])


def urdf_with_rotors(urdf_path: str, drives: list[tuple[str, float, float]], out_dir: str) -> tuple[str, list[Rotor]]:
    """Copy of a URDF with one rotor link per ``(joint, gear, armature)`` in ``drives``.

    Args:
        urdf_path: source URDF.
        drives: (actuated joint name, gear ratio, armature kg m^2); zero armature is skipped.
        out_dir: folder for the generated file (created).

    Returns:
        Path of the generated URDF and the rotors added.
    """
    tree = ET.parse(urdf_path)
    root = tree.getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    rotors: list[Rotor] = []
    for name, gear, armature in drives:
        if armature <= 0:
            continue
        if name not in joints:
            raise ValueError(f"{urdf_path}: no joint {name!r} to put a rotor on")
        je = joints[name]
        axis = _vec(je.find("axis").get("xyz") if je.find("axis") is not None else None, "1 0 0")
        axis /= np.linalg.norm(axis)
        origin = je.find("origin")
        xyz = origin.get("xyz", "0 0 0") if origin is not None else "0 0 0"
        rpy = origin.get("rpy", "0 0 0") if origin is not None else "0 0 0"
        inertia_axis = armature / gear**2
        inertia = inertia_axis * np.outer(axis, axis) + 0.5 * inertia_axis * (np.eye(3) - np.outer(axis, axis))
        rotor = Rotor(name, f"{name}-rotor", f"{name}-rotor-link", je.find("parent").get("link"), float(gear),
                      float(inertia_axis))
        link = ET.SubElement(root, "link", name=rotor.link)
        ine = ET.SubElement(link, "inertial")
        ET.SubElement(ine, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(ine, "mass", value=f"{ROTOR_MASS:.10g}")
        ET.SubElement(ine, "inertia", ixx=f"{inertia[0, 0]:.12g}", ixy=f"{inertia[0, 1]:.12g}",
                      ixz=f"{inertia[0, 2]:.12g}", iyy=f"{inertia[1, 1]:.12g}", iyz=f"{inertia[1, 2]:.12g}",
                      izz=f"{inertia[2, 2]:.12g}")
        rj = ET.SubElement(root, "joint", name=rotor.joint, type="continuous")  # no limit rows
        ET.SubElement(rj, "parent", link=rotor.parent)
        ET.SubElement(rj, "child", link=rotor.link)
        ET.SubElement(rj, "origin", xyz=xyz, rpy=rpy)
        ET.SubElement(rj, "axis", xyz=" ".join(f"{x:.12g}" for x in axis))
        ET.SubElement(rj, "limit", effort="0", velocity="1e6")
        ET.SubElement(rj, "dynamics", damping="0", friction="0")
        rotors.append(rotor)
    text = ET.tostring(root, encoding="unicode")
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{os.path.splitext(os.path.basename(urdf_path))[0]}-rotors-{key}.urdf")
    if not os.path.isfile(path):
        with open(path + f".tmp{os.getpid()}", "w") as fh:
            fh.write(text)
        os.replace(path + f".tmp{os.getpid()}", path)
    return path, rotors
