"""The G1 walks at its command (issue #37): its gait description (robots.g1.GAIT, what a user
writes in a spec's [gait] table), the walking options it needs (the CoP asked at the pivot, the
load transfer at a touchdown), and a short walk on the real engine and QP (slow)."""

import pytest
from example_runs import run_example

import robots
from planners import Stance
from robots import g1 as g1_module
from robots.spec import GaitSpec, SpecError, gait_spec_from_dict
from walking import WalkingConfig, WalkingController
from walking.gaits import spec_options, walking_config


def test_g1_gait_is_its_spec():
    spec = g1_module.GAIT
    spec.validate()
    cfg = walking_config("g1")
    assert (cfg.t_ssp, cfg.z0, cfg.step_width, cfg.z_max) == (spec.T, spec.z0, spec.step_width, spec.swing_height)
    assert (cfg.t_ssp, cfg.z0, cfg.step_width) == (0.3, 0.65, 0.2)  # the published G1 gait numbers
    assert cfg.torso_frame == cfg.wbc.torso_frame == "torso_link"
    assert (cfg.pivot_weight, cfg.transfer_time, cfg.wbc.cop_scale, cfg.z_neg) == (100.0, 0.03, 0.45, 0.0)
    assert cfg.wbc.held_joints == {}  # whole body in the QP: the held-joints route measured worse


def test_gait_table_qp_options_are_read_and_checked():
    given = gait_spec_from_dict({"gait": {"torso_frame": "chest", "pivot_weight": 50.0, "transfer_time": 0.02,
                                          "cop_scale": 0.8, "held_joints": {"arm_*": [100.0, 5.0]},
                                          "held_mode": "acceleration"}})
    config, wbc = spec_options(given)
    assert config == {"pivot_weight": 50.0, "transfer_time": 0.02, "torso_frame": "chest"}
    assert wbc == {"torso_frame": "chest", "cop_scale": 0.8, "held_joints": {"arm_*": (100.0, 5.0)},
                   "held_mode": "acceleration"}
    assert spec_options(GaitSpec()) == ({}, {})
    for table, message in (({"cop_scale": 1.2}, r"gait.cop_scale: must be in \(0, 1\]"),
                           ({"held_joints": {"arm_*": [100.0]}}, r"gait.held_joints.arm_\*: expected \[kp, kd\]"),
                           ({"held_joints": {"arm_*": [100.0, -1.0]}}, r"gait.held_joints.arm_\*.kd: must be >= 0"),
                           ({"held_mode": "stiff"}, "gait.held_mode: must be 'torque' or 'acceleration'"),
                           ({"transfer_time": -0.1}, "gait.transfer_time: must be >= 0")):
        with pytest.raises(SpecError, match=message):
            gait_spec_from_dict({"gait": table})


@pytest.mark.parametrize("field", ["pivot_weight", "transfer_time"])
def test_walking_options_are_checked(field):
    with pytest.raises(ValueError, match=f"{field} must be >= 0"):
        WalkingConfig(**{field: -1.0})


def test_load_transfer_keeps_the_old_stance_foot_in_contact():
    """At a touchdown with transfer_time, the old stance foot stays a contact whose force bound
    ramps from the weight to 0 (its lower bound 0), and is released with its own bounds after."""
    g1 = robots.load("g1")
    walker = WalkingController(g1, walking_config("g1"))
    wbc = walker.wbc
    left, right = wbc.contacts["left"], wbc.contacts["right"]
    bounds = (left.f_min, left.f_max)
    walker.clock.reset("right", 0.0)  # left stood the step that ended: right is the new stance
    walker.enter("walk", Stance.RIGHT)
    walker._begin_transfer(Stance.LEFT)
    weight = g1.total_mass * 9.81
    assert left.active and right.active and not wbc.swing_position["left"].active
    assert (left.f_min, left.f_max) == (0.0, pytest.approx(weight))
    walker._transfer_tick(0.015)
    assert left.f_max == pytest.approx(0.5 * weight)
    walker._transfer_tick(0.03)
    assert not left.active and wbc.swing_position["left"].active and right.active
    assert (left.f_min, left.f_max) == bounds


@pytest.mark.slow
def test_g1_walks_at_0_2_m_per_s(tmp_path):
    s = run_example("walk", tmp_path / "run", "--robot", "g1", "--seed", "1", "--profile", "0:0:3,0.2:0:6",
                    "--no-plot")
    assert not s["fell"] and s["qp_failures"] == 0
    err = s["plateaus"][-1]["error"]
    assert abs(err[0]) < 0.05 and abs(err[1]) < 0.05, s["plateaus"]
    q = s["quality"]
    assert q["pelvis_roll_max_deg"] < 3.0 and q["pelvis_pitch_max_deg"] < 3.0, q
    assert q["torso_pitch_max_deg"] < 5.0, q
    assert set(q["torque_saturation_by_joint"]) == set(robots.load("g1").actuated_joints)
