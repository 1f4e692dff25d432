"""Joints held by a PD outside the QP (wbc.held), the torso orientation task and the CoP scale of
the whole-body controller (issue #37), on the G1's model; the QP is the real one."""

import numpy as np
import pinocchio as pin
import pytest

import robots
from wbc.controller import WbcConfig, WholeBodyController
from wbc.held import HeldJoints

HELD = {"waist_*": (1000.0, 15.0), "*_shoulder_*": (700.0, 15.0)}


@pytest.fixture(scope="module")
def g1():
    return robots.load("g1")


def perturbed(g1, seed=0):
    rng = np.random.default_rng(seed)
    q = g1.q_stand.copy()
    q[7:] += 0.02 * rng.standard_normal(g1.model.nq - 7)
    return q, 0.1 * rng.standard_normal(g1.model.nv)


def test_held_torque_is_the_pd_law_within_the_limits():
    held = HeldJoints(["a", "b", "c"], iq=[7, 8, 9], iv=[6, 7, 8], torque_limit=np.array([10.0, 10.0, 1.0]),
                      gains={"a": (100.0, 2.0), "c": (50.0, 1.0)})
    assert held.motors.tolist() == [0, 2] and held.mask.tolist() == [True, False, True]
    q0 = np.zeros(10)
    q0[7:] = [0.1, 0.2, 0.3]
    held.set_reference(q0)
    q, v = q0.copy(), np.zeros(9)
    q[7], q[9] = 0.12, 0.25
    v[6], v[8] = 0.5, -0.4
    tau = held.torque(q, v)
    assert tau[0] == pytest.approx(100.0 * (0.1 - 0.12) - 2.0 * 0.5)
    assert tau[1] == pytest.approx(1.0)  # 50 * 0.05 + 0.4 = 2.9, clipped to the 1 N m limit
    assert held.motor_torques(tau).tolist() == pytest.approx([tau[0], 0.0, tau[1]])
    assert held.generalized(tau, 9)[[6, 8]].tolist() == pytest.approx(tau.tolist())


def test_first_glob_wins_and_bad_globs_are_named():
    held = HeldJoints(["x_a", "x_b"], [7, 8], [6, 7], np.ones(2), {"x_a": (1.0, 0.0), "x_*": (2.0, 0.0)})
    assert held.kp.tolist() == [1.0, 2.0]
    with pytest.raises(ValueError, match=r"held_joints\.y_\*: matches no actuated joint"):
        HeldJoints(["x_a"], [7], [6], np.ones(1), {"y_*": (1.0, 0.0)})
    with pytest.raises(ValueError, match=r"held_joints\.x_a: expected \(kp, kd\)"):
        HeldJoints(["x_a"], [7], [6], np.ones(1), {"x_a": (1.0, -2.0)})


@pytest.mark.parametrize("field, value, message", [
    ("held_mode", "position", "held_mode must be 'torque' or 'acceleration'"),
    ("held_joints", {"waist_*": (1.0,)}, r"held_joints\.waist_\*: expected \(kp, kd\)"),
    ("cop_scale", 1.5, r"cop_scale must be in \(0, 1\]"),
    ("torso_frame", "", "torso_frame must be a frame name or None"),
])
def test_config_errors_name_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        WbcConfig(**{field: value})


def test_torque_mode_sends_the_pd_torques_the_qp_dynamics_assumed(g1):
    ctrl = WholeBodyController(g1, WbcConfig(held_joints=HELD))
    held = ctrl.held
    assert len(held) == 3 + 6 and np.all(ctrl.posture.weight[held.motors] == 0.0)
    ctrl.set_zero_torque(np.zeros(g1.nu, dtype=bool))  # a gait's mask leaves the held motors to the PD
    assert np.all(ctrl.qp.zero_torque[held.motors]) and not np.any(ctrl.qp.zero_torque[~held.mask])
    q, v = perturbed(g1)
    res = ctrl.compute(q, v)
    assert res.solved
    assert res.tau[held.motors] == pytest.approx(held.torque(q, v), abs=1e-9)
    # the held rows of the dynamics hold with the torques sent (no contact acts on them)
    m, d = g1.model, g1.model.createData()
    M = pin.crba(m, d, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.rnea(m, d, q, v, np.zeros(m.nv))
    residual = M @ res.vdot + h + ctrl.qp.damping * v
    assert residual[held.iv] == pytest.approx(res.tau[held.motors], abs=1e-5)


def test_acceleration_mode_prescribes_the_held_accelerations(g1):
    ctrl = WholeBodyController(g1, WbcConfig(held_joints=HELD, held_mode="acceleration",
                                             held_acceleration=(100.0, 20.0)))
    q, v = perturbed(g1, seed=1)
    res = ctrl.compute(q, v)
    held = ctrl.held
    assert res.solved
    expected = -100.0 * (q[held.iq] - held.q_ref) - 20.0 * v[held.iv]
    assert res.vdot[held.iv] == pytest.approx(expected, abs=1e-6)
    assert res.tau[held.motors] == pytest.approx(held.torque(q, v), abs=1e-9)  # sent: the PD's


def test_without_held_joints_nothing_changes(g1):
    plain, empty = WholeBodyController(g1), WholeBodyController(g1, WbcConfig(held_joints={}))
    q, v = perturbed(g1, seed=2)
    assert np.array_equal(plain.compute(q, v).tau, empty.compute(q, v).tau)


def test_torso_task_follows_the_base_reference(g1):
    ctrl = WholeBodyController(g1, WbcConfig(torso_frame="torso_link"))
    task = ctrl.torso_orientation
    assert task is not None and task in ctrl.qp.tasks
    cache = ctrl.cache
    cache.update(g1.q_stand, np.zeros(g1.model.nv))
    torso0 = cache.placement(cache.frame_id("torso_link")).rotation
    base0 = cache.placement(cache.frame_id(g1.base_frame)).rotation
    assert task.compute_error(cache) == pytest.approx(np.zeros(3), abs=1e-9)  # held at the standing pose
    turn = pin.rpy.rpyToMatrix(0.0, 0.0, 0.4)
    ctrl.set_torso_reference(turn @ base0, np.array([0.0, 0.0, 0.2]))
    assert task.target == pytest.approx(turn @ torso0)
    assert task.v_ref.tolist() == pytest.approx([0.0, 0.0, 0.2])
    with pytest.raises(ValueError, match="torso_frame: no frame 'chest'"):
        WholeBodyController(g1, WbcConfig(torso_frame="chest"))


def test_cop_scale_shrinks_the_sole_rectangle(g1):
    full, scaled = WholeBodyController(g1), WholeBodyController(g1, WbcConfig(cop_scale=0.6))
    a, b = full.contacts["left"], scaled.contacts["left"]
    assert (b.hl, b.hw) == pytest.approx((0.6 * a.hl, 0.6 * a.hw))
