"""Calibration of a plant map: each mapped joint's sign and offset found from the plant.

:func:`calibrate_report` compares plant and controller kinematics at the standing pose,
joint by joint in the model's tree order (parents first, each with the ones before it
already calibrated): the sign from the joint axes in the world, the offset from the
orientation (hinge) or position (slide) of the joint's child body where the plant has a
body of the same name. ``python examples/plant.py calibrate FILE MAP --out NEW.toml``
writes the result. Engine-independent (the backend's ``probe_*`` methods, :mod:`backends.plant_fit`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace


from .base import SimConfig
from .plant_fit import joint_axes
from .plant_map import PlantMap, load_plant_map

log = logging.getLogger(__name__)

__all__ = ["CalibrationReport", "calibrate_report", "calibrate"]


@dataclass
class CalibrationReport:
    """Result of :func:`calibrate_report`.

    Attributes:
        plant_map: the map with calibrated signs and offsets.
        disagreements: (controller joint, "sign" or "offset", map value, calibrated value).
        unchecked: (controller joint, why its offset or sign could not be determined).
    """

    plant_map: PlantMap
    disagreements: list[tuple[str, str, float, float]] = field(default_factory=list)
    unchecked: list[tuple[str, str]] = field(default_factory=list)

    def format(self) -> str:
        lines = [f"calibration: {len(self.disagreements)} disagreement(s) with the map"]
        lines += [f"  {j}: {what} {old:+.6g} in the map, {new:+.6g} from the plant" for j, what, old, new in
                  self.disagreements]
        lines += [f"  {j}: not checked ({why})" for j, why in self.unchecked]
        return "\n".join(lines)


def _plant_backend(robot, plant, pm: PlantMap, backend: str):
    """A user-plant backend without the fit check, for ``backend`` ("mujoco" or "pybullet")."""
    if backend == "pybullet":
        from .user_plant_pybullet import UserPlantPybulletBackend

        return UserPlantPybulletBackend(robot, SimConfig(), plant, pm, check=False)
    from .user_plant import UserPlantBackend

    return UserPlantBackend(robot, SimConfig(), plant, pm, check=False)


def calibrate_report(robot, plant, plant_map, backend: str = "mujoco") -> CalibrationReport:
    """Signs and offsets of the mapped joints from plant and model kinematics at the standing pose.

    Args:
        robot: the controller's :class:`robots.RobotModel`.
        plant: the plant file (MJCF for ``"mujoco"``, URDF for ``"pybullet"``).
        plant_map: a :class:`PlantMap` or its TOML path.
        backend: ``"mujoco"`` or ``"pybullet"``.
    """
    import pinocchio as pin

    pm = plant_map if isinstance(plant_map, PlantMap) else load_plant_map(plant_map)
    sim = _plant_backend(robot, plant, pm, backend)
    out = CalibrationReport(pm)
    try:
        model = robot.model
        data = model.createData()
        order = sorted(sim._mapped, key=model.getJointId)
        q = robot.q_stand
        for j in order:
            k = sim._mapped.index(j)
            sim.reset(q)
            axis_c = joint_axes(robot, data, q, [j])[0]
            axis_p = sim.probe_joint_axes()[k] * sim.plant_map.joints[j].sign   # the plant's own axis
            cos = float(axis_c @ axis_p)
            if abs(cos) < 1.0 - 1e-4:
                out.unchecked.append((j, f"plant axis not parallel to the model's (cos {cos:.4f})"))
                continue
            sign = 1.0 if cos > 0 else -1.0
            cur = sim.plant_map.joints[j]
            if sign != cur.sign:
                out.disagreements.append((j, "sign", cur.sign, sign))
                sim.set_plant_map(sim.plant_map.with_joint(j, sign=sign))
                sim.reset(q)
            jid = model.getJointId(j)
            child_name, child = sim.probe_child_body(j)
            fids = [i for i, f in enumerate(model.frames) if f.type == pin.FrameType.BODY and f.parentJoint == jid
                    and f.name == child_name]
            if child_name in sim.plant_map.skip_bodies:
                out.unchecked.append((j, f"offset: plant body {child_name!r} is in skip_bodies"))
                continue
            if not fids:
                out.unchecked.append((j, f"offset: plant body {child_name!r} has no namesake in the model"))
                continue
            pin.framesForwardKinematics(model, data, sim.state().q)
            of = data.oMf[fids[0]]
            pos, rot = sim.probe_body_pose(child)
            if sim.probe_joint_is_hinge(j):
                delta = float(pin.log3(rot @ of.rotation.T) @ axis_c)
            else:
                delta = float((pos - of.translation) @ axis_c)
            if abs(delta) > 1e-7:
                cur = sim.plant_map.joints[j]
                new = cur.offset + delta
                out.disagreements.append((j, "offset", cur.offset, new))
                sim.set_plant_map(sim.plant_map.with_joint(j, offset=new))
        out.plant_map = replace(sim.plant_map, source=pm.source)
    finally:
        sim.close()
    for j, what, old, new in out.disagreements:
        log.warning("calibration of %s: joint %r %s %+.6g in the map, %+.6g from the plant", plant, j, what, old, new)
    return out


def calibrate(robot, plant, plant_map, backend: str = "mujoco") -> PlantMap:
    """The map with each mapped joint's sign and offset determined from the plant (see :func:`calibrate_report`).

    Disagreements with the given map are logged as warnings.
    """
    return calibrate_report(robot, plant, plant_map, backend).plant_map
