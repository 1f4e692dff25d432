"""Motor rotors for engines without armature (PyBullet).

MuJoCo models a geared motor's rotor inertia as *armature*: ``a = I_rotor * gear^2`` added to
the diagonal of the joint-space mass matrix, nothing else. PyBullet has no such term. Its
mechanical counterpart is a rotor body geared to the joint (``qdot_rotor = ratio * qdot_joint``)
by a ``JOINT_GEAR`` constraint: a disc of axial inertia ``a / ratio^2`` adds ``a`` to the joint's
diagonal. Two ways of holding the disc:

* **rotor bank** (:func:`rotor_bank_urdf`, PyBullet's default): one disc per motor, hinged on a
  separate *fixed-base* body (the bank, no collision shapes) and geared to the robot's joint
  across the two bodies. A disc that does not ride on the robot has no other term: the joint
  gets exactly ``a``, with no coupling to any other coordinate and nothing added to the robot's
  links, which is MuJoCo's armature. The robot stays the robot (its links only), so Bullet's
  articulated-body passes and constraint rows do not grow with the rotors: measured on Cassie
  (zero-torque drop, 2 kHz), ``stepSimulation`` costs about a third of the pairs' below.
* **rotor pairs** (:func:`urdf_with_rotors` with ``drives``, PyBullet's ``armature="pairs"``):
  discs hinged on the joint's parent link. One disc would also couple the joint with the
  parent's rotation by ``a / ratio`` (the rotor's gyroscopic reaction, which MuJoCo leaves out:
  measured, it turns a floating robot's pelvis 3 mrad away from MuJoCo's in 0.1 s), so each
  motor gets a *counter-rotating pair*, ``ratio = +gear`` and ``-gear``, of axial inertia
  ``a / (2 gear^2)`` each: the diagonal gets exactly ``a`` and the couplings cancel, which is
  MuJoCo's armature up to the discs' own inertia on the parent link (``a / gear^2``, below
  4e-4 kg m^2 for Cassie). It adds two links, two gear rows and two motor rows per motor.

The generated URDFs go into ``<robots.cache_root()>/backends/`` under a hash of their content,
next to nothing of the robot package.
"""

from __future__ import annotations

import hashlib
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

#: Mass given to each rotor body, kg (Bullet needs a positive mass; the rotor's real mass is
#: already inside the parent link, so this is kept negligible: 20 rotor discs of the pairs add
#: 2 g to Cassie; the bank's discs ride on a fixed base and add nothing to the robot).
ROTOR_MASS = 1e-4
#: Name of the rotor bank's (fixed) root link.
BANK_ROOT = "rotor-bank"


@dataclass(frozen=True)
class Rotor:
    """One rotor disc: ``link``/``joint`` names of its URDF for actuated ``driven`` joint.

    Attributes:
        driven: the actuated joint's name.
        joint: the rotor hinge's name (``<driven>-rotor`` in the bank, ``<driven>-rotor-a`` or
            ``-b`` for a pair).
        link: the rotor link's name.
        parent: the link the rotor is hinged on (:data:`BANK_ROOT`, or for a pair the driven
            joint's parent link).
        ratio: ``qdot_rotor = ratio * qdot_driven`` (``gear``; ``+gear`` or ``-gear`` for a pair).
        inertia: disc inertia about its axis (``armature / gear^2``; ``armature / (2 gear^2)``
            for a pair), kg m^2.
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


def _disc_inertia(axis: np.ndarray, inertia_axis: float) -> np.ndarray:
    """(3, 3) inertia of a thin disc about its centre: ``inertia_axis`` about the unit ``axis``
    (3,), half of it about every diameter."""
    return inertia_axis * np.outer(axis, axis) + 0.5 * inertia_axis * (np.eye(3) - np.outer(axis, axis))


def urdf_with_rotors(urdf_path: str, drives: list[tuple[str, float, float]], out_dir: str,
                     unlimited: tuple[str, ...] = ()) -> tuple[str, list[Rotor]]:
    """Copy of a URDF for PyBullet, with a counter-rotating rotor pair per ``(joint, gear, armature)``
    in ``drives`` (none: the robot alone).

    Args:
        urdf_path: source URDF.
        drives: (actuated joint name, gear ratio, armature kg m^2); zero armature is skipped.
        out_dir: folder for the generated file (created).
        unlimited: revolute joints written ``continuous`` (no limit): the joints the robot leaves
            unlimited, which its URDF bounds at +-pi only for Pinocchio's sake. Bullet adds two
            limit rows per limited joint to its solver at every step, so this saves
            ``2 * len(unlimited)`` rows (rows that never act: these joints stay far from +-pi).

    Returns:
        Path of the generated URDF (named by a hash of its content) and the rotors added.
    """
    root = ET.parse(urdf_path).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    for name in unlimited:
        if name not in joints:
            raise ValueError(f"{urdf_path}: no joint {name!r} to free of its limit")
        joints[name].set("type", "continuous")  # (the <limit> element stays: effort and velocity)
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
        inertia = _disc_inertia(axis, inertia_axis)
        for suffix, ratio in (("a", float(gear)), ("b", -float(gear))):
            rotor = Rotor(name, f"{name}-rotor-{suffix}", f"{name}-rotor-{suffix}-link", je.find("parent").get("link"),
                          ratio, float(inertia_axis))
            _add_rotor(root, rotor, inertia, axis, xyz, rpy)
            rotors.append(rotor)
    stem = os.path.splitext(os.path.basename(urdf_path))[0]
    return _write(root, out_dir, f"{stem}-rotor-pairs" if rotors else f"{stem}-pybullet"), rotors


def rotor_bank_urdf(robot_name: str, drives: list[tuple[str, float, float]], out_dir: str) -> tuple[str, list[Rotor]]:
    """URDF of a rotor bank: a root link (:data:`BANK_ROOT`, loaded with a fixed base) with one
    disc per ``(joint, gear, armature)`` of ``drives`` on its own hinge about z (zero armature is
    skipped), for ``JOINT_GEAR`` constraints to the robot's joints (see the module docstring).

    Returns:
        Path of the generated URDF (named by a hash of its content) and the rotors, in ``drives``
        order.
    """
    root = ET.Element("robot", name=f"{robot_name}-rotor-bank")
    base = ET.SubElement(root, "link", name=BANK_ROOT)
    ine = ET.SubElement(base, "inertial")
    ET.SubElement(ine, "mass", value=f"{ROTOR_MASS:.10g}")
    ET.SubElement(ine, "inertia", ixx="1e-6", ixy="0", ixz="0", iyy="1e-6", iyz="0", izz="1e-6")
    axis = np.array([0.0, 0.0, 1.0])
    rotors: list[Rotor] = []
    for name, gear, armature in drives:
        if armature <= 0:
            continue
        if gear <= 0:
            raise ValueError(f"joint {name!r}: gear must be > 0, got {gear}")
        inertia_axis = armature / gear**2
        inertia = _disc_inertia(axis, inertia_axis)
        rotor = Rotor(name, f"{name}-rotor", f"{name}-rotor-link", BANK_ROOT, float(gear), float(inertia_axis))
        _add_rotor(root, rotor, inertia, axis, "0 0 0", "0 0 0")
        rotors.append(rotor)
    return _write(root, out_dir, f"{robot_name}-rotors"), rotors


def _write(root: ET.Element, out_dir: str, stem: str) -> str:
    """Write a URDF tree as ``<out_dir>/<stem>-<hash of the text>.urdf`` (unless it holds it already)."""
    ET.indent(root)  # one element a line: PyBullet's XML reader fails on very long lines (G1: 58 rotors)
    text = ET.tostring(root, encoding="unicode")
    key = hashlib.sha256(text.encode()).hexdigest()[:16]
    os.makedirs(out_dir, exist_ok=True)
    path = os.path.join(out_dir, f"{stem}-{key}.urdf")
    if not _holds(path, text):  # missing, or damaged (truncated): written again
        tmp = f"{path}.tmp{os.getpid()}"
        with open(tmp, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    return path


def _holds(path: str, text: str) -> bool:
    """Whether the file at ``path`` holds exactly ``text``."""
    try:
        with open(path) as fh:
            return fh.read() == text
    except (OSError, UnicodeDecodeError):
        return False
