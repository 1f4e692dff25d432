"""Hip-yaw outputs, the stance pivot and turning of the walking controller (real QP, MuJoCo)."""

import numpy as np
import pinocchio as pin
import pytest

import backends
import robots
from harness.commands import Disturbances
from harness.episode import run_episode
from harness.falls import walking_falls
from harness.recorder import TimeSeries
from planners import Stance
from wbc import WholeBodyController
from robots.spatial import rot_z, wrap_angle, yaw_of
from walking import WalkingConfig, WalkingController


@pytest.fixture(scope="module")
def cassie():
    return robots.load("cassie")


def test_leg_yaw_joints_found_from_the_model(cassie):
    """Each leg's yaw joint: the actuated joint nearest the base with a vertical axis."""
    wbc = WholeBodyController(cassie)
    assert {f: j for f, (j, _) in wbc.leg_yaw_joints.items()} == {"left": "left-yaw-op", "right": "right-yaw-op"}
    # the sign is the axis' direction along world z: turning the joint by +dq turns the foot by sign dq
    model = cassie.model
    model_data = model.createData()
    for foot, (joint, sign) in wbc.leg_yaw_joints.items():
        q = cassie.q_stand.copy()
        iq = model.joints[model.getJointId(joint)].idx_q
        fid = model.getFrameId(next(c.body for c in cassie.contacts if c.foot == foot))
        pin.framesForwardKinematics(model, model_data, q)
        yaw0 = yaw_of(model_data.oMf[fid].rotation)
        q[iq] += 0.1
        pin.framesForwardKinematics(model, model_data, q)
        assert wrap_angle(yaw_of(model_data.oMf[fid].rotation) - yaw0) == pytest.approx(0.1 * sign, abs=1e-3)
    assert not wbc.leg_yaw.active  # off by default (standing)
    g1 = WholeBodyController(robots.load("g1"))
    assert {f: j for f, (j, _) in g1.leg_yaw_joints.items()} == {"left": "left_hip_yaw_joint",
                                                                  "right": "right_hip_yaw_joint"}


def test_pivot_is_under_the_passive_ankle(cassie):
    """The S2S origin: the point of the toe-heel line under the foot joint's axis."""
    walker = WalkingController(cassie)
    model, data = cassie.model, cassie.model.createData()
    pin.computeJointJacobians(model, data, cassie.q_stand)
    pin.updateFramePlacements(model, data)
    for foot in ("left", "right"):
        pivot = walker.pivot_position(foot)
        toe, heel = (data.oMf[model.getFrameId(c)].translation for c in cassie.feet[foot])
        # on the contact line
        line = (toe - heel) / np.linalg.norm(toe - heel)
        rel = pivot - heel
        assert np.linalg.norm(rel - rel.dot(line) * line) < 1e-4  # (the sole plane, within 0.1 mm)
        # in the vertical plane through the ankle axis
        j = model.getJointId(f"{foot}-foot-op")
        axis = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[3:, model.joints[j].idx_v]
        normal = np.cross(axis, [0.0, 0.0, 1.0])
        assert abs((pivot - data.oMi[j].translation).dot(normal / np.linalg.norm(normal))) < 1e-4
        sole = data.oMf[model.getFrameId(f"{foot}-sole")].translation
        assert (pivot - sole)[0] == pytest.approx(-0.021, abs=2e-3)  # 2.1 cm behind the sole centre
    sole_walker = WalkingController(cassie, WalkingConfig(s2s_origin="sole"))
    assert np.allclose(sole_walker.pivot_position("left"), walker.cache.placement(walker.sole["left"]).translation)


@pytest.mark.parametrize("stance", [Stance.LEFT, Stance.RIGHT])
@pytest.mark.parametrize("turn", [-0.3, -0.15, 0.0, 0.15, 0.3])
def test_turned_swing_foot_never_crosses_the_stance_foot(cassie, stance, turn):
    walker = WalkingController(cassie)
    lim = walker.config.step_limits.lateral_min
    u_y = walker.geometry.clear_stance_foot(0.0, stance, turn)  # the narrowest step allowed
    sign = stance.lateral_sign
    assert sign * u_y >= lim - 1e-12
    swing = walker.geometry.foot_points[stance.other.value] @ rot_z(turn)[:2, :2].T + [0.0, u_y]
    stance_pts = walker.geometry.foot_points[stance.value]
    gap = sign * (swing[:, None, 1] - stance_pts[None, :, 1])
    assert gap.min() == pytest.approx(lim, abs=1e-9)  # the tightest pair exactly at the limit
    assert walker.geometry.clear_stance_foot(sign * 0.3, stance, turn) == sign * 0.3  # wide steps unchanged


def _walk(controller: str, command, duration: float, drag=(0.0, 0.0), backend: str = "mujoco", **config):
    """Closed loop (harness.episode): ``command(t)`` -> (v_x, v_y, omega_z); returns times, base
    yaw (unwrapped), the walker and the joint trajectory."""
    plant = robots.load("cassie")
    sim = backends.make(backend, plant)
    walker = WalkingController(robots.load("cassie"), WalkingConfig(controller=controller, **config))
    sim.reset(walker.equilibrium_configuration(plant.q_stand))
    force = None
    if any(drag):
        force = lambda t: np.array([drag[0], drag[1], 0.0]) * min(max(t - 1.5, 0.0) / 5.0, 1.0)  # noqa: E731
    ts, qs = [], []

    def record(_, tick):
        ts.append(tick.t)
        qs.append(tick.state.q.copy())

    episode = run_episode(plant, sim, walker, lambda t, dt, state: command(t), duration,
                          Disturbances(pelvis_force=force), TimeSeries(), record=record, fall=walking_falls(0.55))
    sim.close()
    assert not episode.fell, f"fell at t = {episode.fall_state[0]:.2f} s"
    yaws = [yaw_of(pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()) for q in qs]
    return np.array(ts), np.unwrap(yaws), walker, np.array(qs)


@pytest.mark.slow
def test_turn_in_place_90_degrees():
    """0.5 rad/s for pi/2 / 0.5 s, then stop: the heading ends within 10 degrees of 90."""
    t_turn = (np.pi / 2) / 0.5
    t, yaw, walker, _ = _walk("adaptive-state", lambda t: (0.0, 0.0, 0.5 if 2.0 <= t < 2.0 + t_turn else 0.0),
                              2.0 + t_turn + 1.5)
    assert walker.base_heading == pytest.approx(np.pi / 2, abs=0.01)
    assert np.degrees(abs(yaw[-1] - np.pi / 2)) < 10.0
    assert len(walker.steps) > 15 and walker.qp_failures == 0


@pytest.mark.slow
def test_forward_drag_does_not_pin_the_hip_yaw():
    """50 N forward on the pelvis (E5): the hip yaws stay inside their range, heading kept.

    Before the hip-yaw outputs the swing feet landed turned out by 13-24 deg and both hip
    yaws walked to their +-0.384 rad limits within 7.5 s; the heading was lost and the robot
    fell."""
    t, yaw, walker, q = _walk("adaptive-state", lambda t: (0.0, 0.0), 10.0, drag=(50.0, 0.0))
    model = walker.robot.model
    iq = [model.joints[model.getJointId(j)].idx_q for j, _ in walker.wbc.leg_yaw_joints.values()]
    assert np.abs(q[:, iq]).max() < 0.3
    assert np.degrees(np.abs(yaw).max()) < 10.0


@pytest.mark.slow
def test_sideways_drag_lands_where_planned_with_the_learned_pivot_shift():
    """50 N sideways (E5), stepping in place: the pre-impact state is predicted about the pivot
    the learned model stands for (``predict_with_offset``), so the planned foothold holds still
    through the swing and the foot lands where the step was planned.

    Predicted about the stance pivot (H-LIP's flow), the target moved 24 cm within a step, the
    feet landed 4 cm from the planned step and adaptive-state drifted 0.13 m/s (deadbeat gain;
    with LQR it fell at 8.6 s); with the shift: 1.7 cm and 0.025 m/s over steps 80-100."""
    t, _, walker, _ = _walk("adaptive-state", lambda t: (0.0, 0.0), 14.0, drag=(0.0, 50.0))
    late = [s for s in walker.steps if s.t > 9.0]
    assert len(late) > 12
    miss = np.median([abs(s.u_actual[1] - s.u_cmd[1]) for s in late])
    assert miss < 0.025
    d = 50.0 * 0.75 / (walker.robot.total_mass * 9.81)  # the force's pivot shift, 0.115 m
    assert walker.stepping.lateral.pivot_shift() == pytest.approx(d, rel=0.4)
    assert walker.stepping.sagittal.pivot_shift() == pytest.approx(0.0, abs=0.03)
