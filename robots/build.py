"""Generate (and cache) the engine files of a robot variant and build its RobotModel."""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import kinematics
from .description import RobotDescription
from .mjcf import to_mjcf
from .model import RobotModel, add_frames, loop_constraint_models
from .randomize import PlantDraw
from .urdf import to_urdf

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Variant:
    """A model change applied to the description, so every engine receives it.

    Attributes:
        payload_mass: kg of a box fixed on the base (0: none).
        payload_offset: (x, y, z) of the payload centre in the base frame, m.
        leg_mass_scale: factor on the mass and inertia of the robot's leg links (1: none).
        plant: a randomized plant (:func:`robots.draw_plant`), or None.
    """

    payload_mass: float = 0.0
    payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.15)
    leg_mass_scale: float = 1.0
    plant: PlantDraw | None = None

    def apply(self, desc: RobotDescription, leg_patterns: tuple[str, ...]) -> RobotDescription:
        if not np.isfinite(self.payload_mass) or self.payload_mass < 0:
            raise ValueError(f"payload_mass must be a finite number >= 0 kg, got {self.payload_mass}")
        if not np.isfinite(self.leg_mass_scale) or self.leg_mass_scale <= 0:
            raise ValueError(f"leg_mass_scale must be a finite number > 0, got {self.leg_mass_scale}")
        if not np.all(np.isfinite(self.payload_offset)):
            raise ValueError(f"payload_offset must be finite, got {self.payload_offset}")
        if self.plant is not None and not isinstance(self.plant, PlantDraw):
            raise ValueError(f"plant must be a robots.PlantDraw (see robots.draw_plant), got {self.plant!r}")
        if self.payload_mass > 0:
            desc = desc.with_payload(self.payload_mass, np.asarray(self.payload_offset, float))
        if self.leg_mass_scale != 1.0:
            desc = desc.with_scaled_masses(self.leg_mass_scale, leg_patterns)
        if self.plant is not None:
            desc = self.plant.apply(desc)
        return desc


def cache_root() -> str:
    """``$STEPWISE_CACHE`` or ``~/.cache/stepwise``."""
    return os.environ.get("STEPWISE_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "stepwise"))


def _source_hash(sources: list[str], variant: Variant) -> str:
    h = hashlib.sha256()
    here = os.path.dirname(os.path.abspath(__file__))
    for f in sorted(os.listdir(here)):
        if f.endswith(".py"):
            with open(os.path.join(here, f), "rb") as fh:
                h.update(fh.read())
    for s in sources:
        with open(s, "rb") as fh:
            h.update(fh.read())
    h.update(repr(variant).encode())
    return h.hexdigest()[:16]


def solve_standing(model: pin.Model, desc: RobotDescription, free_joints: list[str], q0: np.ndarray,
                   loops_residual, loops_jacobian) -> tuple[np.ndarray, float]:
    """Standing pose: loops closed and every contact point on the floor (z = 0).

    Moves the base height, the passive joints and ``free_joints``; everything else stays at q0.
    """
    data = model.createData()
    free = [2] + [int(model.joints[model.getJointId(j)].idx_v) for j in free_joints]

    def residual(q: np.ndarray) -> np.ndarray:
        pin.framesForwardKinematics(model, data, q)
        feet = [kinematics.frame_position(model, data, c.name)[2] for c in desc.contacts]
        return np.concatenate([loops_residual(q), feet])

    def jacobian(q: np.ndarray) -> np.ndarray:
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        feet = [pin.getFrameJacobian(model, data, model.getFrameId(c.name), pin.LOCAL_WORLD_ALIGNED)[2]
                for c in desc.contacts]
        return np.vstack([loops_jacobian(q), np.array(feet)])

    return kinematics.solve_least_squares(model, q0, residual, free, jacobian)


def build_model(desc: RobotDescription, sources: list[str], variant: Variant, stand_free_joints: list[str],
                leg_patterns: tuple[str, ...] = ()) -> RobotModel:
    """Apply ``variant``, write MJCF/URDF to the cache, solve the stance, return the model."""
    desc = variant.apply(desc, leg_patterns)
    key = _source_hash(sources, variant)
    folder = os.path.join(cache_root(), f"{desc.name}-{key}")
    os.makedirs(folder, exist_ok=True)
    mjcf_path = os.path.join(folder, f"{desc.name}.xml")
    urdf_path = os.path.join(folder, f"{desc.name}.urdf")
    stand_path = os.path.join(folder, "stand.json")
    if os.path.isfile(stand_path):
        with open(stand_path) as fh:
            stand = json.load(fh)
        desc.keyframe, desc.base_pose = stand["keyframe"], np.asarray(stand["base_pose"])
    else:
        log.info("generating %s in %s", desc.name, folder)
        with open(mjcf_path, "w") as fh:
            fh.write(to_mjcf(desc, plant=variant.plant))
        model = pin.buildModelAndConstraintsFromMJCF(mjcf_path)[0]
        add_frames(model, desc)
        tmp = RobotModel(desc.name, desc, mjcf_path, urdf_path, model, [], np.zeros(model.nq))
        q0 = pin.neutral(model)
        q0[:7] = desc.base_pose
        for name, angle in desc.keyframe.items():
            q0[tmp.joint_q_index(name)] = angle
        free = [j for j in tmp.passive_joints if j not in tmp.spring_joints] + stand_free_joints
        q0, _ = tmp.close_loops(q0)
        q, res = solve_standing(model, desc, free, q0, tmp.loop_residual, tmp.loop_jacobian)
        if res > 1e-7:
            raise RuntimeError(f"{desc.name}: standing pose not found (residual {res:.2e} m)")
        desc.keyframe = {j.name: float(q[tmp.joint_q_index(j.name)]) for j in desc.joints}
        desc.base_pose = q[:7].copy()
        with open(stand_path + ".tmp", "w") as fh:
            json.dump({"keyframe": desc.keyframe, "base_pose": desc.base_pose.tolist()}, fh, indent=1)
        os.replace(stand_path + ".tmp", stand_path)
    if not (os.path.isfile(mjcf_path) and os.path.isfile(urdf_path)) or os.path.getmtime(mjcf_path) < os.path.getmtime(stand_path):
        for path, text in ((mjcf_path, to_mjcf(desc, plant=variant.plant)), (urdf_path, to_urdf(desc))):
            with open(path + ".tmp", "w") as fh:
                fh.write(text)
            os.replace(path + ".tmp", path)
    model = pin.buildModelAndConstraintsFromMJCF(mjcf_path)[0]
    add_frames(model, desc)
    q_stand = pin.neutral(model)
    q_stand[:7] = desc.base_pose
    rm = RobotModel(desc.name, desc, mjcf_path, urdf_path, model, [], q_stand, cache_dir=folder,
                    stand_free_joints=list(stand_free_joints), plant=variant.plant)
    for name, angle in desc.keyframe.items():
        q_stand[rm.joint_q_index(name)] = angle
    rm.loop_constraints = loop_constraint_models(model, desc)
    return rm
