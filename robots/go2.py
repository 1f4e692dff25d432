"""Unitree Go2 quadruped (15 kg, 12 motors), from example-robot-data's ``go2_description``.

Legs FL, FR, RL, RR with hip (abduction, x), thigh and calf (y) joints; nq = 19, nv = 18,
nu = 12. Everything stepwise adds is in :func:`spec`, loaded through :func:`robots.from_urdf`:

* one contact point per foot: the ``*_foot`` link (0.04 kg, fixed to the calf) has a convex
  foot mesh reaching 0.0229 m below its origin; the contact is a 0.02 m sphere touching
  there (a point foot);
* torque limits: the URDF ``effort`` (23.7 N m hip and thigh, 45.43 N m calf), gear 1;
* the URDF's rotor bodies (``*_rotor``, 0.089 kg each, fixed) are kept as fixed masses; no
  armature (the URDF gives none);
* visuals: the URDF visuals are COLLADA (``.dae``), which MuJoCo does not read, so the convex
  collision meshes (STL) are shown instead;
* the SRDF's ``standing`` pose (hip +-0.068, thigh 0.785, calf -1.44), base height solved.
"""

from __future__ import annotations

import os

from .description import RobotDescription
from .spec import FootSpec, RobotSpec, StandSpec

LEGS = ("FL", "FR", "RL", "RR")
FOOT_BOTTOM = 0.0229
FOOT_RADIUS = 0.02
STAND_ANGLES = {f"{leg}_{j}_joint": a for leg in LEGS
                for j, a in (("hip", 0.068 if leg[1] == "L" else -0.068), ("thigh", 0.785), ("calf", -1.44))}
STAND_HEIGHT = 0.335


def description_dir() -> str:
    from ._erd import erd_robot_dir

    return erd_robot_dir("go2_description")


def urdf_path() -> str:
    return os.path.join(description_dir(), "urdf", "go2.urdf")


def spec() -> RobotSpec:
    """The Go2's :class:`robots.RobotSpec` (see the module docstring)."""
    feet = [FootSpec(leg, f"{leg}_foot", points=[(0.0, 0.0, -FOOT_BOTTOM)], point_names=[f"{leg}-foot"],
                     radius=FOOT_RADIUS) for leg in LEGS]
    return RobotSpec(name="go2", base="base", feet=feet, stand=StandSpec(STAND_HEIGHT, dict(STAND_ANGLES)),
                     leg_links=["*_hip", "*_thigh", "*_calf", "*_foot"], visuals="collision")


def build_description() -> RobotDescription:
    from .custom import description_from_urdf

    return description_from_urdf(urdf_path(), spec())


def load(**variant):
    """The Go2's :class:`robots.RobotModel`, loaded through :func:`robots.from_urdf`."""
    from .custom import from_urdf

    return from_urdf(urdf_path(), spec(), **variant)
