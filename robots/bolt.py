"""ODRI Bolt, a 1.3 kg point-foot biped, from example-robot-data's ``bolt_description``.

Bolt has 3 motors per leg (hip abduction HAA about x, hip flexion HFE and knee KFE about y),
no hip yaw and no ankle: each leg ends in a massless ``*_FOOT`` link whose mesh is a sphere of
radius 0.016 m at the link origin. nq = 13, nv = 12, nu = 6. Everything stepwise adds is in
:func:`spec`, loaded through the public :func:`robots.from_urdf`:

* one contact point per foot, the lowest point of the 0.016 m foot sphere (a point foot);
* torque limits of 2.7 N m: the URDF's ``effort="1000"`` is a placeholder. 2.7 N m is the
  ODRI drive's peak (motor constant 0.025 N m/A, 12 A, 9:1 belt reduction);
* armature 0 (the URDF gives none), no damping;
* a standing pose with the feet under the hips (HAA 0), the knees bent 1.2 rad and the hips
  flexed 0.68 rad, the base about 0.38 m high. Two points span no area: the COM must stand
  right above the line between the feet, or the robot pitches over while it settles and
  launches (at HFE 0.6 the COM was 2.3 cm behind the feet, and the walk began with the COM
  moving backwards at 0.14 m/s; at 0.68 it is 1 mm in front). The SRDF's ``standing`` pose
  has HAA -0.3/+0.3, which puts the feet nearly under the base centre: too narrow.
"""

from __future__ import annotations

import os

from .description import RobotDescription
from .spec import FootSpec, RobotSpec, StandSpec

FOOT_RADIUS = 0.016
TORQUE_LIMIT = 2.7
STAND_ANGLES = {"FL_HFE": 0.68, "FL_KFE": -1.2, "FR_HFE": 0.68, "FR_KFE": -1.2}
STAND_HEIGHT = 0.35


def description_dir() -> str:
    from ._erd import erd_robot_dir

    return erd_robot_dir("bolt_description")


def urdf_path() -> str:
    return os.path.join(description_dir(), "robots", "bolt.urdf")


def spec() -> RobotSpec:
    """Bolt's :class:`robots.RobotSpec` (see the module docstring)."""
    feet = [FootSpec(side, f"{prefix}_FOOT", points=[(0.0, 0.0, -FOOT_RADIUS)], point_names=[f"{side}-foot"],
                     radius=FOOT_RADIUS) for side, prefix in (("left", "FL"), ("right", "FR"))]
    return RobotSpec(name="bolt", base="base_link", feet=feet, stand=StandSpec(STAND_HEIGHT, dict(STAND_ANGLES)),
                     torque_limits={"*": TORQUE_LIMIT}, leg_links=["*_SHOULDER", "*_UPPER_LEG", "*_LOWER_LEG"],
                     mesh_dirs=[os.path.join(description_dir(), "meshes", "stl")])


def build_description() -> RobotDescription:
    from .custom import description_from_urdf

    return description_from_urdf(urdf_path(), spec())


def load(**variant):
    """Bolt's :class:`robots.RobotModel`, loaded through :func:`robots.from_urdf`."""
    from .custom import from_urdf

    return from_urdf(urdf_path(), spec(), **variant)
