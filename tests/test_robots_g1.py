"""The Unitree G1 model agrees across Pinocchio (MJCF, generated URDF, source URDF), MuJoCo and PyBullet."""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
from bullet_fk import bullet_com, bullet_point, bullet_set

import robots
from robots import g1 as g1_module
from robots import urdf_reader

N_RANDOM = 20


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


def mj_qpos(q):
    """Pinocchio q (x y z qx qy qz qw ...) -> MuJoCo qpos (x y z qw qx qy qz ...)."""
    return np.concatenate([q[:3], [q[6]], q[3:6], q[7:]])


def pin_q(qpos):
    return np.concatenate([qpos[:3], qpos[4:7], qpos[3:4], qpos[7:]])


@pytest.fixture(scope="module")
def mj(g1):
    m = mujoco.MjModel.from_xml_path(g1.mjcf_path)
    return m, mujoco.MjData(m)


@pytest.fixture(scope="module")
def bullet(g1):
    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(g1.urdf_path, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
    yield cid, body
    pb.disconnect(cid)


@pytest.fixture(scope="module")
def source_urdf_model():
    """Pinocchio's own parse of example-robot-data's G1 URDF (the reference)."""
    model = pin.buildModelFromUrdf(g1_module.urdf_path(), pin.JointModelFreeFlyer())
    return model, model.createData()


@pytest.fixture(scope="module")
def configs(g1):
    rng = np.random.default_rng(0)
    return [g1.q_stand] + [g1.random_configuration(rng) for _ in range(N_RANDOM)]


def reorder(q, g1, model):
    """q of the stepwise model -> q of another Pinocchio model with the same joint names."""
    out = q.copy()
    for j in g1.description.joints:
        out[model.joints[model.getJointId(j.name)].idx_q] = q[g1.joint_q_index(j.name)]
    return out


def urdf_mass_sum(path):
    return sum(float(m.get("value")) for m in ET.parse(path).getroot().iter("mass"))


def test_structure(g1):
    desc = g1.description
    assert (g1.model.nq, g1.model.nv, g1.nu) == (36, 35, 29)
    assert g1.actuated_joints == [j.name for j in desc.joints] and not g1.passive_joints
    assert g1.base_frame == "pelvis" and not g1.loops and not g1.spring_joints
    assert set(g1.feet) == {"left", "right"} and all(len(v) == 4 for v in g1.feet.values())
    np.testing.assert_array_equal(g1.gear, 1.0)
    source = g1_module.read_source()
    np.testing.assert_array_equal(g1.torque_limit, [source.joints[j].effort for j in g1.actuated_joints])
    assert g1.torque_limit.max() == 139.0 and g1.torque_limit.min() == 5.0


def test_armature_reaches_mujoco_and_pinocchio(g1, mj):
    m, _ = mj
    for j in g1.actuated_joints:
        arm = g1.description.body_of_joint(j).joint.armature
        assert arm > 0
        jid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)
        # the MJCF writer prints armature with 6 significant digits
        assert m.dof_armature[m.jnt_dofadr[jid]] == pytest.approx(arm, rel=1e-5)
        assert g1.model.armature[g1.joint_v_index(j)] == m.dof_armature[m.jnt_dofadr[jid]]
    assert g1_module.ARMATURE["knee_joint"] == pytest.approx(0.025101925, rel=1e-9)


def test_total_mass_equals_urdf_in_all_engines(g1, mj, bullet, source_urdf_model):
    expected = urdf_mass_sum(g1_module.urdf_path())
    assert expected == pytest.approx(pin.computeTotalMass(source_urdf_model[0]), abs=1e-12)
    cid, body = bullet
    pb_mass = sum(pb.getDynamicsInfo(body, i, physicsClientId=cid)[0]
                  for i in range(-1, pb.getNumJoints(body, physicsClientId=cid)))
    assert g1.total_mass == pytest.approx(expected, abs=1e-9)
    assert float(mj[0].body_mass.sum()) == pytest.approx(expected, abs=1e-9)
    assert pb_mass == pytest.approx(expected, abs=1e-9)


def test_standing_pose_flat_and_balanced(g1):
    q = g1.q_stand
    kf = g1.description.keyframe
    assert -0.3 <= kf["left_hip_pitch_joint"] <= -0.1 and 0.3 <= kf["left_knee_joint"] <= 0.6
    pts = np.array([g1.frame_position(q, c.name) for c in g1.contacts])
    assert np.abs(pts[:, 2]).max() <= 1e-6
    for side in ("left", "right"):  # the soles are level: the roll link z axis is vertical
        rot = g1.data.oMf[g1.model.getFrameId(f"{side}_ankle_roll_link")].rotation
        assert rot[2, 2] == pytest.approx(1.0, abs=1e-9)
    # COM strictly inside the convex support polygon (the hull of the 8 sole points)
    com = g1.com(q)[:2]
    hull = convex_hull(pts[:, :2])
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        edge, rel = b - a, com - a
        assert edge[0] * rel[1] - edge[1] * rel[0] > 0.01 * np.linalg.norm(edge), "COM must lie inside"


def convex_hull(points):
    """Counter-clockwise convex hull (Andrew's monotone chain) of 2-D points (n, 2)."""
    pts = sorted(map(tuple, points))

    def turn(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and turn(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def test_fk_and_com_agree_everywhere(g1, mj, bullet, source_urdf_model, configs):
    m, d = mj
    cid, body = bullet
    gen_model, _ = robots.pinocchio_from_urdf(g1.urdf_path, g1.description)
    gen_data = gen_model.createData()
    src_model, src_data = source_urdf_model
    worst = {"mujoco": 0.0, "pybullet": 0.0, "pin-urdf": 0.0, "source-urdf": 0.0}
    for q in configs:
        d.qpos[:] = mj_qpos(q)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        links = bullet_set(cid, body, g1, q)
        q_gen, q_src = reorder(q, g1, gen_model), reorder(q, g1, src_model)
        pin.framesForwardKinematics(gen_model, gen_data, q_gen)
        pin.framesForwardKinematics(src_model, src_data, q_src)
        for c in g1.contacts:
            p_pin = g1.frame_position(q, c.name)
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, c.body)
            p_mj = d.xpos[bid] + d.xmat[bid].reshape(3, 3) @ c.point
            p_src = src_data.oMf[src_model.getFrameId(c.body)].act(c.point)
            for key, p in (("mujoco", p_mj), ("pybullet", bullet_point(cid, body, links, c.body, c.point)),
                           ("pin-urdf", gen_data.oMf[gen_model.getFrameId(c.name)].translation),
                           ("source-urdf", p_src)):
                worst[key] = max(worst[key], np.abs(p - p_pin).max())
        com = g1.com(q)
        for key, c in (("mujoco", d.subtree_com[0]), ("pybullet", bullet_com(cid, body, links)),
                       ("pin-urdf", pin.centerOfMass(gen_model, gen_data, q_gen)),
                       ("source-urdf", pin.centerOfMass(src_model, src_data, q_src))):
            worst[key] = max(worst[key], np.abs(c - com).max())
    print("max FK/COM disagreement (m):", worst)
    assert max(worst.values()) <= 1e-6, worst


def test_mass_matrix_agrees_with_mujoco(g1, mj, configs):
    m, d = mj
    worst = 0.0
    for q in configs[:5]:
        d.qpos[:] = mj_qpos(q)
        mujoco.mj_forward(m, d)
        mmj = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, mmj)
        mp = pin.crba(g1.model, g1.data, q)
        mp = np.triu(mp) + np.triu(mp, 1).T
        t = np.eye(m.nv)  # MuJoCo's free-joint linear velocity is in the world frame
        t[:3, :3] = pin.Quaternion(q[6], *q[3:6]).toRotationMatrix()
        worst = max(worst, np.abs(t.T @ mmj @ t - mp).max() / np.abs(mp).max())
    print("max relative mass-matrix disagreement:", worst)
    assert worst <= 1e-9


def test_mujoco_keyframe_stands_on_the_sole_spheres(g1, mj):
    m, _ = mj
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    np.testing.assert_allclose(pin_q(d.qpos), g1.q_stand, atol=1e-9)
    mujoco.mj_forward(m, d)
    floor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    for c in g1.contacts:
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, c.name)
        assert d.geom_xpos[gid][2] - c.radius == pytest.approx(0.0, abs=1e-6)
    touching = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))
                for con in d.contact[:d.ncon] for g in (con.geom1, con.geom2) if g != floor}
    assert touching <= {c.name for c in g1.contacts}


def test_mujoco_zero_torque_drop(g1, mj):
    m, _ = mj
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    d.qpos[2] += 0.05  # released 5 cm above the floor
    for _ in range(int(0.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert d.qpos[2] < g1.q_stand[2] - 0.02, "without torques the knees must give way"


def test_payload_variant(g1):
    heavy = robots.load("g1", payload_mass=5.0)
    assert heavy.total_mass - g1.total_mass == pytest.approx(5.0, abs=1e-9)
    assert heavy.cache_dir != g1.cache_dir
    for c in heavy.contacts:
        assert abs(heavy.frame_position(heavy.q_stand, c.name)[2]) <= 1e-6


def test_sensor_frames_are_kept_as_placements():
    frames = g1_module.sensor_frames()
    assert set(frames) == {"imu_in_pelvis", "imu_in_torso", "d435_link", "mid360_link"}
    body, t = frames["imu_in_pelvis"]
    assert body == "pelvis"
    np.testing.assert_allclose(t[:3, 3], [0.04525, 0.0, -0.08339])


URDF_SNIPPET = """<robot name="toy">
  <material name="red"><color rgba="1 0 0 1"/></material>
  <link name="base"><inertial><mass value="2"/><inertia ixx="1" iyy="1" izz="1"/></inertial>
    <visual><geometry><mesh filename="package://toy/meshes/part.stl"/></geometry><material name="red"/></visual>
  </link>
  <link name="wheel"><inertial><origin xyz="0 0 0.1" rpy="0 0 1.5707963267948966"/><mass value="1"/>
    <inertia ixx="0.1" iyy="0.2" izz="0.3"/></inertial>
    <collision><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.2" length="0.05"/></geometry></collision>
    <collision><geometry><mesh filename="package://toy/meshes/part.stl"/></geometry></collision>
  </link>
  <link name="sensor"/>
  <link name="arm"><inertial><mass value="0.5"/><inertia ixx="0.01" iyy="0.01" izz="0.01"/></inertial></link>
  <joint name="spin" type="continuous"><parent link="base"/><child link="wheel"/>
    <origin xyz="1 0 0" rpy="0 0 0"/><axis xyz="0 2 0"/><dynamics damping="0.3" friction="1"/></joint>
  <joint name="mount" type="fixed"><parent link="base"/><child link="sensor"/><origin xyz="0 0 0.5"/></joint>
  <joint name="swing" type="revolute"><parent link="sensor"/><child link="arm"/><origin xyz="0 0 0.25"/>
    <limit lower="-1" upper="2" effort="7" velocity="3"/></joint>
</robot>"""


def test_urdf_reader_general_features(tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "part.stl").write_text("solid x\nendsolid x\n")
    path = tmp_path / "toy.urdf"
    path.write_text(URDF_SNIPPET)
    urdf = urdf_reader.read_urdf(str(path), str(tmp_path / "meshes"))
    assert urdf.root == "base" and urdf.total_mass == 3.5
    assert urdf.joints["swing"].effort == 7.0
    desc = urdf_reader.to_description(urdf)
    assert [b.name for b in desc.bodies] == ["base", "wheel", "arm"]
    spin = desc.body("wheel").joint
    assert spin.kind == "revolute" and spin.lower is None and spin.upper is None and spin.damping == 0.3
    np.testing.assert_allclose(spin.axis, [0, 1, 0])
    assert desc.body("base").visuals[0].mesh == str(tmp_path / "meshes" / "part.stl")
    np.testing.assert_allclose(desc.body("base").visuals[0].rgba, [1, 0, 0, 1])
    assert [g.kind for g in desc.body("wheel").collisions] == ["cylinder"]  # collision meshes skipped
    np.testing.assert_allclose(desc.body("wheel").inertial.inertia, np.diag([0.2, 0.1, 0.3]), atol=1e-12)
    arm = desc.body("arm")  # re-attached across the massless sensor link
    assert arm.parent == "base" and (arm.joint.lower, arm.joint.upper) == (-1.0, 2.0)
    np.testing.assert_allclose(arm.placement[:3, 3], [0, 0, 0.75])
    assert urdf_reader.massless_frames(urdf)["sensor"][0] == "base"
    with_meshes = urdf_reader.read_urdf(str(path), str(tmp_path / "meshes"), collision_meshes=True)
    assert [g.kind for g in with_meshes.links["wheel"].collisions] == ["cylinder", "mesh"]
    # without mesh_dir a package:// name is looked for by its path tail next to the URDF
    found = urdf_reader.read_urdf(str(path))
    assert found.links["base"].visuals[0].mesh == str(tmp_path / "meshes" / "part.stl")
    path.write_text(URDF_SNIPPET.replace("package://toy/meshes/part.stl", "package://toy/meshes/gone.stl"))
    with pytest.raises(FileNotFoundError, match="gone.stl"):
        urdf_reader.read_urdf(str(path))
    path.write_text(URDF_SNIPPET.replace('type="continuous"', 'type="prismatic"'))
    with pytest.raises(ValueError, match="prismatic"):
        urdf_reader.to_description(urdf_reader.read_urdf(str(path), str(tmp_path / "meshes")))


def test_known_robots_lists_g1():
    assert "g1" in robots.known_robots()
