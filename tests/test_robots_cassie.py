"""The Cassie model agrees across Pinocchio (MJCF and URDF), MuJoCo and PyBullet."""

import mujoco
import numpy as np
import pinocchio as pin
import pybullet as pb
import pytest
from bullet_fk import bullet_com, bullet_point, bullet_set

import robots

N_RANDOM = 20


def mj_qpos(q):
    """Pinocchio q (x y z qx qy qz qw ...) -> MuJoCo qpos (x y z qw qx qy qz ...)."""
    return np.concatenate([q[:3], [q[6]], q[3:6], q[7:]])


@pytest.fixture(scope="module")
def mj(cassie):
    m = mujoco.MjModel.from_xml_path(cassie.mjcf_path)
    return m, mujoco.MjData(m)


@pytest.fixture(scope="module")
def bullet(cassie):
    cid = pb.connect(pb.DIRECT)
    body = pb.loadURDF(cassie.urdf_path, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
    yield cid, body
    pb.disconnect(cid)


def configurations(cassie):
    rng = np.random.default_rng(0)
    return [cassie.q_stand] + [cassie.random_configuration(rng) for _ in range(N_RANDOM)]


@pytest.fixture(scope="module")
def configs(cassie):
    return configurations(cassie)


def test_total_mass_in_all_engines(cassie, mj, bullet):
    cid, body = bullet
    pb_mass = sum(pb.getDynamicsInfo(body, i, physicsClientId=cid)[0]
                  for i in range(-1, pb.getNumJoints(body, physicsClientId=cid)))
    for mass in (cassie.total_mass, float(mj[0].body_mass.sum()), pb_mass):
        assert abs(mass - 33.3) <= 0.1


def test_structure(cassie):
    assert cassie.model.nv == 30 and cassie.nu == 10
    assert len(cassie.spring_joints) == 4 and len(cassie.loops) == 4
    assert set(cassie.feet) == {"left", "right"}
    np.testing.assert_allclose(sorted(cassie.torque_limit)[-1], 195.2)


def test_mobility_is_20(cassie, configs):
    assert cassie.mobility() == 20 == 6 + 10 + 4
    assert cassie.mobility(configs[5]) == 20


def test_standing_pose_closed_and_flat(cassie):
    assert np.abs(cassie.loop_residual(cassie.q_stand)).max() <= 1e-6
    for c in cassie.contacts:
        assert abs(cassie.frame_position(cassie.q_stand, c.name)[2]) <= 1e-6
    com = cassie.com(cassie.q_stand)
    toes = [cassie.frame_position(cassie.q_stand, f"{s}-toe") for s in ("left", "right")]
    heels = [cassie.frame_position(cassie.q_stand, f"{s}-heel") for s in ("left", "right")]
    xs = [p[0] for p in toes + heels]
    assert min(xs) < com[0] < max(xs), "COM must lie above the support polygon"


def test_random_configurations_close_loops(cassie, configs):
    for q in configs:
        assert np.abs(cassie.loop_residual(q)).max() <= 1e-6


def test_fk_and_com_agree_pinocchio_mujoco_pybullet(cassie, mj, bullet, configs):
    m, d = mj
    cid, body = bullet
    urdf_model, _ = robots.pinocchio_from_urdf(cassie.urdf_path, cassie.description)
    urdf_data = urdf_model.createData()
    worst = {"mujoco": 0.0, "pybullet": 0.0, "pin-urdf": 0.0}
    for q in configs:
        d.qpos[:] = mj_qpos(q)
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        links = bullet_set(cid, body, cassie, q)
        q_urdf = q.copy()
        for j in cassie.description.joints:  # the URDF parser orders joints its own way
            q_urdf[urdf_model.joints[urdf_model.getJointId(j.name)].idx_q] = q[cassie.joint_q_index(j.name)]
        pin.framesForwardKinematics(urdf_model, urdf_data, q_urdf)
        for c in cassie.contacts:
            p_pin = cassie.frame_position(q, c.name)
            bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, c.body)
            p_mj = d.xpos[bid] + d.xmat[bid].reshape(3, 3) @ c.point
            p_pb = bullet_point(cid, body, links, c.body, c.point)
            p_urdf = urdf_data.oMf[urdf_model.getFrameId(c.name)].translation
            worst["mujoco"] = max(worst["mujoco"], np.abs(p_mj - p_pin).max())
            worst["pybullet"] = max(worst["pybullet"], np.abs(p_pb - p_pin).max())
            worst["pin-urdf"] = max(worst["pin-urdf"], np.abs(p_urdf - p_pin).max())
        com = cassie.com(q)
        worst["mujoco"] = max(worst["mujoco"], np.abs(d.subtree_com[0] - com).max())
        worst["pybullet"] = max(worst["pybullet"], np.abs(bullet_com(cid, body, links) - com).max())
        worst["pin-urdf"] = max(worst["pin-urdf"],
                                np.abs(pin.centerOfMass(urdf_model, urdf_data, q_urdf) - com).max())
    print("max FK/COM disagreement (m):", worst)
    assert max(worst.values()) <= 1e-6, worst


def test_mass_matrix_agrees_with_mujoco(cassie, mj, configs):
    m, d = mj
    worst = 0.0
    for q in configs:
        d.qpos[:] = mj_qpos(q)
        mujoco.mj_forward(m, d)
        mmj = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, mmj)
        # MuJoCo's free-joint velocity is (world linear, local angular); Pinocchio's is
        # (local linear, local angular): map with v_lin_world = R v_lin_local.
        mp = pin.crba(cassie.model, cassie.data, q)
        mp = np.triu(mp) + np.triu(mp, 1).T
        t = np.eye(m.nv)
        t[:3, :3] = pin.Quaternion(q[6], *q[3:6]).toRotationMatrix()
        worst = max(worst, np.abs(t.T @ mmj @ t - mp).max() / np.abs(mp).max())
    print("max relative mass-matrix disagreement:", worst)
    assert worst <= 1e-9


def test_payload_adds_exactly_its_mass_everywhere(cassie):
    heavy = robots.load("cassie", payload_mass=10.0)
    assert heavy.total_mass - cassie.total_mass == pytest.approx(10.0, abs=1e-9)
    m = mujoco.MjModel.from_xml_path(heavy.mjcf_path)
    assert m.body_mass.sum() - cassie.total_mass == pytest.approx(10.0, abs=1e-9)
    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(heavy.urdf_path, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        pb_mass = sum(pb.getDynamicsInfo(body, i, physicsClientId=cid)[0]
                      for i in range(-1, pb.getNumJoints(body, physicsClientId=cid)))
    finally:
        pb.disconnect(cid)
    assert pb_mass - cassie.total_mass == pytest.approx(10.0, abs=1e-6)
    assert heavy.com(heavy.q_stand)[2] > cassie.com(cassie.q_stand)[2]  # carried on top


def test_leg_scale_matches_paper_mass():
    heavy_legs = robots.load("cassie", leg_mass_scale=2.5)
    assert heavy_legs.total_mass == pytest.approx(45.2, abs=0.5)
    m = mujoco.MjModel.from_xml_path(heavy_legs.mjcf_path)
    assert m.body_mass.sum() == pytest.approx(heavy_legs.total_mass, abs=1e-9)


def test_mujoco_passive_fall_stays_finite_and_closed(cassie, mj):
    m, _ = mj
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    worst = 0.0
    for i in range(int(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        if i % 20 == 0:
            q = np.concatenate([d.qpos[:3], d.qpos[4:7], d.qpos[3:4], d.qpos[7:]])
            worst = max(worst, np.abs(cassie.loop_residual(q)).max())
    assert np.isfinite(d.qpos).all()
    assert worst <= 1e-3
    assert d.qpos[2] < cassie.q_stand[2] - 0.05, "without torques the robot must collapse"


def test_bad_input():
    with pytest.raises(ValueError, match="unknown robot 'nao'.*cassie"):
        robots.load("nao")
    with pytest.raises(ValueError, match="payload_mass"):
        robots.load("cassie", payload_mass=-1)
    with pytest.raises(ValueError, match="leg_mass_scale"):
        robots.load("cassie", leg_mass_scale=0)


def test_cache_regenerates_on_variant_change(cassie):
    other = robots.load("cassie", payload_mass=2.0)
    assert other.cache_dir != cassie.cache_dir
    assert robots.load("cassie").cache_dir == cassie.cache_dir
