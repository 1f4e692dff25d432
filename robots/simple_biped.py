"""A simple point-foot biped, generated: the worked example of "your own biped" (README).

:func:`write` makes a folder with ``simple_biped.urdf`` (primitives only: a box base, cylinder
legs, sphere feet; no mesh) and ``simple_biped.toml``, the robot spec that walks with
``python examples/walk.py --robot DIR/simple_biped.toml``::

    python -m robots.simple_biped DIR

The biped is Bolt-like: 3 motors per leg (hip roll about x, hip pitch and knee about y, 4 N m
each), two 0.2 m leg segments, a point foot of radius 0.015 m, and a torso (a 0.3 kg box) on a
waist pitch motor above a 0.7 kg base: 1.76 kg in all, 7 motors. Its base's centre of mass is
placed so that the whole COM stands right above the line between the feet in the standing pose
(hip pitch 0.6 rad, knee -1.2 rad, waist 0): two points cannot hold it elsewhere.
The foot frames are level in that pose, so each foot's contact point, 0.015 m below the
frame, is the lowest point of its sphere there.
The spec's ``[gait]`` table says one thing, what a robot with a torso needs (the G1's gait
chose between the same two): ``held_joints``, the waist held upright by a joint PD outside the
QP (kp 20 N m/rad, kd 0.5 N m s/rad: 9 mrad of sag under the torso's 0.18 N m of gravity), so
that the QP does not swing the torso to balance; ``torso_frame = "torso"`` (an orientation task
on the torso in the QP) is the other way, commented in the spec. Measured (adaptive-state, the
derived profile, MuJoCo / PyBullet): held, COM height error RMS 0.70 / 0.78 cm and a motor at
its limit on 16 / 17 % of the ticks; torso task, 0.92 / 1.02 cm and 19 / 21 %; the biped
without a torso (1 kg base), 0.63 / 0.79 cm and 14 / 16 %. Everything else (T, z0, the step
width and limits, the swing height, the fall height and the profile) is derived from the
model (``walking.gaits.spec_gait``).
"""

from __future__ import annotations

import math
import os
import sys

NAME = "simple_biped"
BASE_SIZE = (0.12, 0.22, 0.08)  # m, box
BASE_MASS = 0.7  # kg (with the torso: the 1 kg body of a Bolt-like biped)
HIP_Y = 0.1  # m: hip roll axes at y = +-HIP_Y
SEGMENT = 0.2  # m: thigh and shank lengths
LEG_RADIUS = 0.015
MASSES = {"hip": 0.1, "thigh": 0.2, "shank": 0.08}  # kg
TORSO_SIZE = (0.08, 0.12, 0.12)  # m, box on the waist pitch axis, its centre TORSO_SIZE[2] / 2 above it
TORSO_MASS = 0.3  # kg
FOOT_RADIUS = 0.015
EFFORT = 4.0  # N m
STAND = {"hip_pitch": 0.6, "knee": -1.2}  # rad: the foot right under the hip


def _inertia_box(m: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    return m * (y * y + z * z) / 12, m * (x * x + z * z) / 12, m * (x * x + y * y) / 12


def _inertia_rod(m: float, r: float, length: float) -> tuple[float, float, float]:
    side = m * (3 * r * r + length * length) / 12
    return side, side, m * r * r / 2


def _inertial(m: float, xyz: tuple[float, float, float], diag: tuple[float, float, float]) -> str:
    return (f'<inertial><origin xyz="{xyz[0]:.6f} {xyz[1]:.6f} {xyz[2]:.6f}"/><mass value="{m}"/>'
            f'<inertia ixx="{diag[0]:.3e}" ixy="0" ixz="0" iyy="{diag[1]:.3e}" iyz="0" izz="{diag[2]:.3e}"/></inertial>')


def base_com_offset() -> float:
    """x (m) of the base's centre of mass that puts the robot's COM above its feet when standing.

    A segment of length L at pitch angle a (about y) has its far end at ``-L sin(a)`` in x; the
    thigh (hip pitch p) and shank (p + knee) centres then sit at ``-L/2 sin(p)`` and
    ``-L sin(p) - L/2 sin(p + k)``, the foot at ``-L (sin p + sin(p + k))`` (0 for k = -2 p).
    """
    p, k = STAND["hip_pitch"], STAND["knee"]
    foot = -SEGMENT * (math.sin(p) + math.sin(p + k))
    thigh = -SEGMENT / 2 * math.sin(p)
    shank = -SEGMENT * math.sin(p) - SEGMENT / 2 * math.sin(p + k)
    legs = 2 * (MASSES["thigh"] * (thigh - foot) + MASSES["shank"] * (shank - foot) + MASSES["hip"] * (0.0 - foot))
    torso = TORSO_MASS * (0.0 - foot)  # (upright above the base's origin)
    return -(legs + torso) / BASE_MASS + foot


def urdf() -> str:
    """The URDF text of the biped."""
    bx, by, bz = BASE_SIZE
    links = [f'<link name="base_link">{_inertial(BASE_MASS, (base_com_offset(), 0, 0), _inertia_box(BASE_MASS, bx, by, bz))}'
             f'<visual><geometry><box size="{bx} {by} {bz}"/></geometry></visual>'
             f'<collision><geometry><box size="{bx} {by} {bz}"/></geometry></collision></link>']
    tx, ty, tz = TORSO_SIZE
    links.append(f'<link name="torso">{_inertial(TORSO_MASS, (0, 0, tz / 2), _inertia_box(TORSO_MASS, tx, ty, tz))}'
                 f'<visual><origin xyz="0 0 {tz / 2}"/><geometry><box size="{tx} {ty} {tz}"/></geometry></visual></link>')
    joints = [f'<joint name="waist_pitch" type="revolute"><parent link="base_link"/><child link="torso"/>'
              f'<origin xyz="0 0 {bz / 2}"/><axis xyz="0 1 0"/>'
              f'<limit lower="-1.0" upper="1.0" effort="{EFFORT}" velocity="30"/></joint>']
    rod = f'<cylinder radius="{LEG_RADIUS}" length="{SEGMENT}"/>'
    half = f'<origin xyz="0 0 {-SEGMENT / 2}"/>'
    for side, sign in (("L", 1), ("R", -1)):
        links.append(f'<link name="{side}_hip">{_inertial(MASSES["hip"], (0, 0, 0), _inertia_box(MASSES["hip"], 0.04, 0.04, 0.04))}'
                     '<visual><geometry><box size="0.04 0.04 0.04"/></geometry></visual></link>')
        for seg in ("thigh", "shank"):
            m = MASSES[seg]
            links.append(f'<link name="{side}_{seg}">{_inertial(m, (0, 0, -SEGMENT / 2), _inertia_rod(m, LEG_RADIUS, SEGMENT))}'
                         f'<visual>{half}<geometry>{rod}</geometry></visual></link>')
        links.append(f'<link name="{side}_foot"><visual><geometry><sphere radius="{FOOT_RADIUS}"/></geometry></visual></link>')
        limit = f'<limit lower="{-math.pi:.4f}" upper="{math.pi:.4f}" effort="{EFFORT}" velocity="30"/>'
        joints += [
            f'<joint name="{side}_hip_roll" type="revolute"><parent link="base_link"/><child link="{side}_hip"/>'
            f'<origin xyz="0 {sign * HIP_Y} {-bz / 2}"/><axis xyz="1 0 0"/>{limit}</joint>',
            f'<joint name="{side}_hip_pitch" type="revolute"><parent link="{side}_hip"/><child link="{side}_thigh"/>'
            f'<origin xyz="0 0 0"/><axis xyz="0 1 0"/>{limit}</joint>',
            f'<joint name="{side}_knee" type="revolute"><parent link="{side}_thigh"/><child link="{side}_shank"/>'
            f'<origin xyz="0 0 {-SEGMENT}"/><axis xyz="0 1 0"/>{limit}</joint>',
            f'<joint name="{side}_foot_fixed" type="fixed"><parent link="{side}_shank"/><child link="{side}_foot"/>'
            # the foot frame level when standing: its contact point (0, 0, -r) is the sphere's lowest point
            f'<origin xyz="0 0 {-SEGMENT}" rpy="0 {-(STAND["hip_pitch"] + STAND["knee"]):.6f} 0"/></joint>',
        ]
    body = "\n  ".join(links + joints)
    return f'<?xml version="1.0"?>\n<robot name="{NAME}">\n  {body}\n</robot>\n'


def spec_toml() -> str:
    """The robot spec (TOML) of the biped: its ``[gait]`` table names the torso, the rest is derived."""
    height = 2 * SEGMENT * math.cos(STAND["hip_pitch"]) + BASE_SIZE[2] / 2 + FOOT_RADIUS
    angles = ", ".join([*(f"{side}_{j} = {a}" for side in ("L", "R") for j, a in STAND.items()), "waist_pitch = 0.0"])
    feet = "".join(f'\n[[feet]]\nname = "{foot}"\nbody = "{side}_foot"\npoints = [[0.0, 0.0, {-FOOT_RADIUS}]]\n'
                   f'radius = {FOOT_RADIUS}\n' for foot, side in (("left", "L"), ("right", "R")))
    return (f'# {NAME}: generated by robots.simple_biped (python -m robots.simple_biped DIR)\n'
            f'name = "{NAME}"\nurdf = "{NAME}.urdf"\nbase = "base_link"\nleg_links = ["*_thigh", "*_shank"]\n'
            f'{feet}\n[stand]\nheight = {height:.3f}\nangles = {{ {angles} }}\n\n'
            '# How it walks: every key may be given, the missing ones are derived from the model\n'
            '# (walking.gaits.spec_gait): T, z0, step_width, swing_height, fall_height,\n'
            '# touchdown_force, profile, step_limits = { sagittal_max, lateral_min, lateral_max }\n'
            '[gait]\n'
            '# the waist held by a joint PD outside the QP, [kp N m/rad, kd N m s/rad]\n'
            'held_joints = { "waist_pitch" = [20.0, 0.5] }\n'
            '# or: the torso level by an orientation task in the QP (roll, pitch 0, yaw the heading)\n'
            '# torso_frame = "torso"\n')


def write(folder: str) -> str:
    """Write ``simple_biped.urdf`` and ``simple_biped.toml`` into ``folder`` (made if missing);
    return the TOML's path."""
    os.makedirs(folder, exist_ok=True)
    with open(os.path.join(folder, f"{NAME}.urdf"), "w") as fh:
        fh.write(urdf())
    path = os.path.join(folder, f"{NAME}.toml")
    with open(path, "w") as fh:
        fh.write(spec_toml())
    return path


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m robots.simple_biped DIR")
    print(write(sys.argv[1]))
