"""Load any legged robot from its URDF or MJCF and a :class:`~robots.spec.RobotSpec`.

    >>> import robots
    >>> spec, path, kind = robots.load_spec("my_robot.toml")          # doctest: +SKIP
    >>> model = robots.from_urdf(path, spec)                          # doctest: +SKIP
    >>> model = robots.from_spec_file("my_robot.toml", payload_mass=2.0)  # doctest: +SKIP

The built-in G1, Bolt and Go2 are loaded this way (``robots/g1.py``, ``bolt.py``, ``go2.py``
only write their spec). The result is a :class:`~robots.model.RobotModel` like Cassie's: its
MJCF (MuJoCo, Pinocchio) and URDF (PyBullet) are generated from one description, cached, and
its standing pose is solved with every contact point on the floor.
"""

from __future__ import annotations

import logging
import os

import numpy as np

from . import spatial
from .description import Actuator, ContactPoint, Inertial, LoopClosure, RobotDescription
from .spec import FootSpec, RobotSpec, SpecError
from .urdf_reader import UrdfModel, massless_frames, read_urdf, to_description

log = logging.getLogger(__name__)

#: mesh formats every engine here reads (MuJoCo: STL/OBJ; COLLADA is not read by MuJoCo)
MESH_FORMATS = (".stl", ".obj")


def _check_spec(spec: RobotSpec) -> None:
    if not isinstance(spec, RobotSpec):
        raise SpecError(f"spec: expected a robots.RobotSpec, got {type(spec).__name__}")
    spec.validate()


def _foot_contacts(desc: RobotDescription, frames: dict[str, tuple[str, np.ndarray]], foot: FootSpec,
                   where: str, source: str) -> list[ContactPoint]:
    """Contact points of one foot in the frame of the body that carries them."""
    if foot.body in frames:  # a massless link merged into its parent
        body_name, t_body_link = frames[foot.body]
    else:
        try:
            desc.body(foot.body)
        except KeyError:
            raise SpecError(f"{where}.body: no link {foot.body!r} in {source}") from None
        body_name, t_body_link = foot.body, np.eye(4)
    body = desc.body(body_name)
    up_link = np.asarray(foot.up, float)
    up = t_body_link[:3, :3] @ up_link
    out: list[ContactPoint] = []
    if foot.spheres:
        spheres = [g for g in body.collisions if g.kind == "sphere"]
        if not spheres:
            raise SpecError(f"{where}.spheres: link {foot.body!r} has no collision spheres in {source}")
        for k, g in enumerate(spheres):
            r = float(g.size[0])
            out.append(ContactPoint(f"{foot.name}_{k}", body_name, g.placement[:3, 3] - r * up, up.copy(), r,
                                    foot=foot.name))
    else:
        names = foot.point_names or [f"{foot.name}_{k}" for k in range(len(foot.points))]
        for n, p in zip(names, foot.points):
            point = spatial.transform_point(t_body_link, np.asarray(p, float))
            out.append(ContactPoint(n, body_name, point, up.copy(), float(foot.radius), foot=foot.name))
    if foot.spheres or foot.drop_collision_spheres:
        body.collisions = [g for g in body.collisions if g.kind != "sphere"]
    return out


def _select_visuals(urdf: UrdfModel, visuals: str) -> None:
    """Keep the visual meshes the engines read (see :data:`MESH_FORMATS`); collision meshes only as visuals."""
    dropped: set[str] = set()
    for link in urdf.links.values():
        meshes_c = [g for g in link.collisions if g.kind == "mesh"]
        link.collisions = [g for g in link.collisions if g.kind != "mesh"]
        if visuals == "collision":
            link.visuals = [g for g in link.visuals if g.kind != "mesh"] + meshes_c
        elif visuals == "none":
            link.visuals = [g for g in link.visuals if g.kind != "mesh"]
        keep = []
        for g in link.visuals:
            if g.kind == "mesh" and os.path.splitext(g.mesh)[1].lower() not in MESH_FORMATS:
                dropped.add(os.path.basename(g.mesh))
                continue
            keep.append(g)
        link.visuals = keep
    if dropped:
        log.warning("visual meshes dropped (not STL/OBJ; try visuals = \"collision\"): %s", ", ".join(sorted(dropped)))


def description_from_urdf(path: str, spec: RobotSpec) -> RobotDescription:
    """The :class:`RobotDescription` of a URDF and its spec (standing pose not yet solved).

    Raises:
        SpecError: a spec field that does not fit the URDF (the message names it).
        FileNotFoundError: no URDF, or a mesh it names is missing.
    """
    _check_spec(spec)
    source = os.path.basename(path)
    mesh_dirs = spec.mesh_dirs or None
    urdf = read_urdf(path, mesh_dirs, collision_meshes=spec.visuals == "collision")
    _select_visuals(urdf, spec.visuals)
    if spec.base not in urdf.links:
        raise SpecError(f"base: no link {spec.base!r} in {source}")
    try:
        desc = to_description(urdf, spec.base)
    except ValueError as err:
        raise SpecError(f"base: {err}") from None
    desc.name = spec.name
    desc.friction = float(spec.friction)
    joints = {j.name: j for j in desc.joints}
    _apply_joint_tables(desc, spec, joints, {n: j.effort for n, j in urdf.joints.items()}, "the URDF has no effort")
    frames = massless_frames(urdf)
    for i, foot in enumerate(spec.feet):
        desc.contacts += _foot_contacts(desc, frames, foot, f"feet[{i}]", source)
    names = [c.name for c in desc.contacts]
    if len(set(names)) != len(names):
        raise SpecError(f"feet: contact point names repeat: {sorted(n for n in set(names) if names.count(n) > 1)}")
    for i, lc in enumerate(spec.loops):
        ends = []
        for b, p, attr in ((lc.body1, lc.point1, "body1"), (lc.body2, lc.point2, "body2")):
            if b in frames:
                b, t = frames[b]
                p = spatial.transform_point(t, np.asarray(p, float))
            elif b not in {x.name for x in desc.bodies}:
                raise SpecError(f"loops[{i}].{attr}: no link {b!r} in {source}")
            ends.append((b, np.asarray(p, float)))
        desc.loops.append(LoopClosure(lc.name, ends[0][0], ends[0][1], ends[1][0], ends[1][1]))
    _apply_stand(desc, spec, joints)
    for pat_i, pat in enumerate(spec.leg_links):
        import fnmatch

        if not any(fnmatch.fnmatchcase(b.name, pat) for b in desc.bodies):
            raise SpecError(f"leg_links[{pat_i}]: no link matches {pat!r}")
    try:
        desc.validate()
    except ValueError as err:
        raise SpecError(f"spec: {err}") from None
    return desc


def _check_globs(field: str, patterns: list[str], joints: dict) -> None:
    import fnmatch

    for k, pat in enumerate(patterns):
        if not any(fnmatch.fnmatchcase(j, pat) for j in joints):
            raise SpecError(f"{field}[{k}]: no joint matches {pat!r} (joints: {', '.join(joints)})")


def _apply_stand(desc: RobotDescription, spec: RobotSpec, joints: dict) -> None:
    for j in spec.stand.angles:
        if j not in joints:
            raise SpecError(f"stand.angles.{j}: no moving joint {j!r}")
    for k, j in enumerate(spec.stand.free_joints):
        if j not in joints:
            raise SpecError(f"stand.free_joints[{k}]: no moving joint {j!r}")
    desc.keyframe = {j: float(a) for j, a in spec.stand.angles.items()}
    desc.base_pose = np.array([0.0, 0.0, float(spec.stand.height), 0.0, 0.0, 0.0, 1.0])


def _apply_joint_tables(desc: RobotDescription, spec: RobotSpec, joints: dict, file_limits: dict,
                        missing: str) -> None:
    """The spec's actuated joints, torque limits, gears, armature and damping onto ``desc``
    (torque limits the spec does not give come from ``file_limits``, joint -> N m; ``missing``
    says why a joint has none)."""
    _check_globs("actuated", spec.actuated, joints)
    for table in ("torque_limits", "gears", "armature", "damping"):
        _check_globs(table, list(getattr(spec, table)), joints)
    for j in desc.joints:
        arm, damp = spec.lookup("armature", j.name), spec.lookup("damping", j.name)
        if arm is not None:
            j.armature = arm
        if damp is not None:
            j.damping = damp
        if not spec.is_actuated(j.name):
            continue
        limit = spec.lookup("torque_limits", j.name)
        if limit is None:
            limit = file_limits.get(j.name)
        if not limit:
            raise SpecError(f"torque_limits: no limit for joint {j.name!r} ({missing})")
        gear = spec.lookup("gears", j.name) or 1.0
        desc.actuators.append(Actuator(j.name.removesuffix("_joint"), j.name, gear, float(limit) / gear))



def from_description(desc: RobotDescription, spec: RobotSpec, sources: list[str], payload_mass: float = 0.0,
                     payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.15), leg_mass_scale: float = 1.0,
                     plant=None):
    """Build (or take from the cache) the :class:`RobotModel` of a description made from ``spec``."""
    from .build import build_model, checked_variant

    variant = checked_variant(spec.name, payload_mass, payload_offset, leg_mass_scale, plant)
    if leg_mass_scale != 1.0 and not spec.leg_links:
        raise ValueError(f"bad variant of {spec.name!r}: leg_mass_scale needs leg_links in the spec")
    return build_model(desc, sources, variant, stand_free_joints=list(spec.stand.free_joints),
                       leg_patterns=tuple(spec.leg_links), key_extra=repr(spec))


def from_urdf(path: str, spec: RobotSpec, payload_mass: float = 0.0,
              payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.15), leg_mass_scale: float = 1.0,
              plant=None):
    """Load a robot from a URDF file and its :class:`RobotSpec`.

    Args:
        path: URDF file (meshes: see ``RobotSpec.mesh_dirs``).
        spec: base, feet, actuators, loops and standing-pose hint.
        payload_mass, payload_offset, leg_mass_scale, plant: a model variant, as in :func:`robots.load`.

    Returns:
        a :class:`robots.RobotModel` (its files generated once and cached).

    Raises:
        SpecError: a spec field is wrong (the message starts with the field name).
    """
    if not isinstance(path, str) or not os.path.isfile(path):
        raise FileNotFoundError(f"URDF file not found: {path!r}")
    desc = description_from_urdf(path, spec)
    return from_description(desc, spec, [path], payload_mass, payload_offset, leg_mass_scale, plant)


def from_spec_file(path: str, **variant):
    """Load the robot a spec TOML file describes (its ``urdf = ...`` or ``mjcf = ...``); see :func:`from_urdf`."""
    from .spec import load_spec

    spec, file, kind = load_spec(path)
    loader = from_urdf if kind == "urdf" else from_mjcf
    return loader(file, spec, **variant)


def description_from_spec_file(path: str) -> RobotDescription:
    """The nominal description of the robot of a spec TOML file (for plant draws)."""
    from .spec import load_spec

    spec, file, kind = load_spec(path)
    return description_from_urdf(file, spec) if kind == "urdf" else description_from_mjcf(file, spec)


# ---------------------------------------------------------------------- MJCF
def description_from_mjcf(path: str, spec: RobotSpec) -> RobotDescription:
    """The :class:`RobotDescription` of an MJCF file (compiled by MuJoCo) and its spec.

    Read from the compiled model: the body tree below ``spec.base`` (its free joint is the
    floating base), hinge joints (range, damping, armature, stiffness, frictionloss), inertials,
    and primitive collision/visual geoms. Meshes are not carried over (the generated files show
    the primitives only); actuators come from the spec, as for a URDF (torque limits from
    ``torque_limits`` or the MJCF motor's ``forcerange``/``ctrlrange`` times its gear).
    One hinge per body at the body origin is supported (others raise SpecError).
    """
    import mujoco

    from .description import Body, Geometry, Joint

    _check_spec(spec)
    source = os.path.basename(path)
    try:
        m = mujoco.MjModel.from_xml_path(path)
    except ValueError as err:
        raise FileNotFoundError(f"{path}: MuJoCo does not load it ({err})") from None
    body_name = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}" for i in range(m.nbody)]
    if spec.base not in body_name:
        raise SpecError(f"base: no body {spec.base!r} in {source}")
    base_id = body_name.index(spec.base)

    def rot(q: np.ndarray) -> np.ndarray:
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, q)
        return mat.reshape(3, 3)

    def pose(pos, quat) -> np.ndarray:
        return spatial.make_transform(rot(quat), np.asarray(pos, float))

    def geometry(g: int) -> Geometry | None:
        kind = {mujoco.mjtGeom.mjGEOM_SPHERE: "sphere", mujoco.mjtGeom.mjGEOM_BOX: "box",
                mujoco.mjtGeom.mjGEOM_CYLINDER: "cylinder"}.get(int(m.geom_type[g]))
        if kind is None:
            return None
        s = m.geom_size[g]
        size = {"sphere": s[:1], "box": 2 * s[:3], "cylinder": np.array([s[0], 2 * s[1]])}[kind]
        return Geometry(kind, pose(m.geom_pos[g], m.geom_quat[g]), size=np.array(size, float), rgba=m.geom_rgba[g].copy())

    bodies: list[Body] = []
    joint_limit: dict[str, float] = {}
    for i in range(m.nbody):
        chain, k = [], i
        while k != 0 and k != base_id:
            chain.append(k)
            k = int(m.body_parentid[k])
        if k != base_id:
            continue
        jids = [j for j in range(m.njnt) if m.jnt_bodyid[j] == i]
        if i == base_id:
            if not jids or m.jnt_type[jids[0]] != mujoco.mjtJoint.mjJNT_FREE:
                raise SpecError(f"base: body {spec.base!r} has no free joint in {source}")
            joint = Joint("root", "free")
            placement = np.eye(4)
        else:
            if len(jids) > 1:
                raise SpecError(f"spec: body {body_name[i]!r} has {len(jids)} joints in {source} (one hinge per body)")
            if jids and m.jnt_type[jids[0]] != mujoco.mjtJoint.mjJNT_HINGE:
                raise SpecError(f"spec: joint of body {body_name[i]!r} is not a hinge in {source}")
            placement = pose(m.body_pos[i], m.body_quat[i])
            if jids:
                j = jids[0]
                if np.linalg.norm(m.jnt_pos[j]) > 1e-9:
                    raise SpecError(f"spec: joint {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)!r} is not at "
                                    f"its body origin in {source}")
                dof = int(m.jnt_dofadr[j])
                lo, hi = (float(m.jnt_range[j][0]), float(m.jnt_range[j][1])) if m.jnt_limited[j] else (None, None)
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
                joint = Joint(name, "revolute", m.jnt_axis[j].copy(), lo, hi, float(m.dof_damping[dof]),
                              float(m.dof_armature[dof]), float(m.jnt_stiffness[j]), float(m.qpos_spring[m.jnt_qposadr[j]]),
                              float(m.dof_frictionloss[dof]))
            else:
                joint = Joint(f"{body_name[i]}_fixed", "fixed")
        r = rot(m.body_iquat[i])
        mass = float(m.body_mass[i])
        if mass <= 0:
            raise SpecError(f"spec: body {body_name[i]!r} is massless in {source}")
        inertial = Inertial(mass, m.body_ipos[i].copy(), r @ np.diag(m.body_inertia[i]) @ r.T)
        visuals, collisions = [], []
        for g in range(m.ngeom):
            if m.geom_bodyid[g] == i and (geo := geometry(g)) is not None:
                (collisions if m.geom_contype[g] or m.geom_conaffinity[g] else visuals).append(geo)
        parent = None if i == base_id else body_name[int(m.body_parentid[i])]
        bodies.append(Body(body_name[i], parent, placement, joint, inertial, visuals, collisions))
    for a in range(m.nu):
        j = int(m.actuator_trnid[a][0])
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        gear = float(m.actuator_gear[a][0])
        rng = m.actuator_forcerange[a] if m.actuator_forcelimited[a] else m.actuator_ctrlrange[a] * abs(gear)
        joint_limit[name] = float(max(abs(rng[0]), abs(rng[1])))
    desc = RobotDescription(spec.name, bodies, base_frame=spec.base, friction=float(spec.friction))
    joints = {j.name: j for j in desc.joints}
    _apply_joint_tables(desc, spec, joints, joint_limit, f"no motor on it in {source}")
    for i, foot in enumerate(spec.feet):
        desc.contacts += _foot_contacts(desc, {}, foot, f"feet[{i}]", source)
    for i, lc in enumerate(spec.loops):
        for attr in ("body1", "body2"):
            if getattr(lc, attr) not in body_name:
                raise SpecError(f"loops[{i}].{attr}: no body {getattr(lc, attr)!r} in {source}")
        desc.loops.append(LoopClosure(lc.name, lc.body1, np.asarray(lc.point1, float), lc.body2,
                                      np.asarray(lc.point2, float)))
    _apply_stand(desc, spec, joints)
    try:
        desc.validate()
    except ValueError as err:
        raise SpecError(f"spec: {err}") from None
    return desc


def from_mjcf(path: str, spec: RobotSpec, payload_mass: float = 0.0,
              payload_offset: tuple[float, float, float] = (0.0, 0.0, 0.15), leg_mass_scale: float = 1.0,
              plant=None):
    """Load a robot from an MJCF file and its :class:`RobotSpec` (see :func:`description_from_mjcf`
    for what is read); arguments and result as :func:`from_urdf`."""
    if not isinstance(path, str) or not os.path.isfile(path):
        raise FileNotFoundError(f"MJCF file not found: {path!r}")
    desc = description_from_mjcf(path, spec)
    return from_description(desc, spec, [path], payload_mass, payload_offset, leg_mass_scale, plant)
