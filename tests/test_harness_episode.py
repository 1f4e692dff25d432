"""harness: the episode loop and its tick, the walking controller's telemetry and the recorder
(real QP and MuJoCo, short runs)."""

import numpy as np
import pytest

import backends
import robots
from harness.commands import ComDip, Disturbances, VelocityBiasRamp, VelocityProfile
from harness.episode import Episode, Tick, run_episode
from harness.falls import standing_falls, walking_falls
from harness.recorder import TimeSeries
from planners import Stance
from walking import STANCE_CODES, StandingController, WalkingController, WalkingTelemetry
from walking.gaits import ROBOT_GAITS, gait, walking_config


def test_recorder_grows_and_keeps_rows():
    series = TimeSeries()
    for k in range(3000):  # past two doublings
        series.add(t=k * 1e-3, q=[k, -k, 2 * k], solved=k % 2 == 0)
    arr = series.arrays()
    assert arr["t"].shape == (3000,) and arr["q"].shape == (3000, 3) and arr["q"].dtype == np.float64
    np.testing.assert_array_equal(arr["q"][1234], [1234, -1234, 2468])
    assert arr["solved"][:3].tolist() == [1.0, 0.0, 1.0] and series.rows("q") == 3000 and "t" in series
    with pytest.raises(ValueError, match="column 'q': row 3000 has shape \\(2,\\)"):
        series.add(q=[1.0, 2.0])
    assert series.rows("step_t") == 0 and "step_t" not in series.arrays()


def test_recorder_checks_every_row_shape_on_its_fast_path():
    series = TimeSeries()
    series.add_columns({"t": 0.0, "q": np.zeros(3), "ok": True, "n": np.float64(2.0)})
    series.add_columns({"t": 1.0, "q": np.ones(3), "ok": False, "n": 3})
    with pytest.raises(ValueError, match="column 't': row 2 has shape \\(3,\\)"):
        series.add_columns({"t": np.ones(3)})       # an array where the rows are scalars
    with pytest.raises(ValueError, match="column 'q': row 2 has shape \\(\\)"):
        series.add_columns({"q": 1.0})              # a float where the rows are (3,)
    with pytest.raises(ValueError, match="column 'q': row 2 has shape \\(2,\\)"):
        series.add_columns({"q": (1.0, 2.0)})       # a sequence of another shape
    arr = series.arrays()
    assert arr["ok"].tolist() == [1.0, 0.0] and arr["n"].tolist() == [2.0, 3.0] and series.rows("q") == 2
    np.testing.assert_array_equal(arr["q"], [[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])


def test_velocity_profile_is_the_rate_limited_plateaus():
    """The command (its cached plateau lookup) against the definition: each tick moves the last
    command towards the plateau of t by at most rate * dt (np.clip), the same figures."""
    plateaus = [(0.0, 0.0, 1.0), (0.5, 0.0, 2.0), (1.0, 0.1, 0.3, 1.0), (0.0, 0.3, 2.0)]
    prof = VelocityProfile(plateaus, 1.5, 0.5)
    cmd = np.zeros(3)
    limit = np.array([0.5, 0.5, prof.yaw_rate]) * 1e-3
    for k in range(8000):
        t = k * 1e-3
        cmd = cmd + np.clip(prof.target(t) - cmd, -limit, limit)
        got = prof(t, 1e-3)
        assert np.array_equal(got, cmd), (t, got, cmd)
    assert got.tolist() == [0.0, 0.3, 0.0] and prof(20.0, 1e-3).tolist() == [0.0, 0.3, 0.0]


def test_gaits_build_a_walking_controller_without_an_example():
    g1 = robots.load("g1")
    cfg = walking_config("g1", controller="hlip")
    assert (cfg.t_ssp, cfg.z0, cfg.step_width, cfg.zero_stance_ankle_torque) == (0.3, 0.65, 0.2, False)  # robots.g1.GAIT
    assert cfg.controller == "hlip"
    WalkingController(g1, cfg)
    assert gait("cassie", "lateral").t_ssp == 0.4 and set(ROBOT_GAITS) == {"cassie", "g1", "bolt", "go2"}
    with pytest.raises(ValueError, match="--preset lateral is a Cassie gait"):
        gait("g1", "lateral")
    with pytest.raises(ValueError, match="no gait for robot 'atlas'"):
        gait("atlas")


@pytest.fixture(scope="module")
def walk():
    """2.2 s of Cassie walking in place (settle 0.5 s, launch 1 s, then steps), E4 bias on."""
    robot = robots.load("cassie")
    sim = backends.make("mujoco", robot)
    walker = WalkingController(robot, walking_config("cassie"))
    sim.reset(walker.equilibrium_configuration(robot.q_stand))
    series = TimeSeries()
    t0 = walker.config.settle_time + walker.config.launch_time
    bias = VelocityBiasRamp(0.2, t0, ramp=0.5)
    episode = run_episode(robot, sim, walker, VelocityProfile([(0.0, 0.0, 10.0)], t0, 0.5), 2.2,
                          Disturbances(velocity_bias=bias), series, fall=walking_falls(0.55))
    sim.close()
    return episode, walker, series.arrays()


def test_walking_telemetry_and_its_columns(walk):
    episode, walker, z = walk
    n = 2200
    assert episode.ticks == n and not episode.fell and episode.wall_s > 0
    for name, shape in (("t", ()), ("q", (walker.robot.model.nq,)), ("com", (3,)), ("v_cmd", (3,)),
                        ("base_heading_cmd", ()), ("u_cmd", (2,)), ("solved", ()), ("x_sagittal", (2,)),
                        ("x_lateral", (2,)), ("swing_ref", (3,)), ("target_foothold", (3,)),
                        ("predicted_state", (6,)), ("stance", ()), ("stance_sole", (3,)), ("swing_foot", (3,)),
                        ("com_height_ref", ()), ("tau", (walker.robot.nu,))):
        assert z[name].shape == (n, *shape), name
    tel = episode.last.telemetry
    assert isinstance(tel, WalkingTelemetry) and tel.phase == "walk" and isinstance(tel.stance, Stance)
    assert set(np.unique(z["stance"])) <= set(STANCE_CODES.values())
    walking = z["t"] >= 1.5
    # the COM height reference (above the stance sole) tends to z0; the stance sole is on the floor
    assert abs(z["com_height_ref"][-1] - walker.config.z0) < 0.05
    assert np.abs(z["stance_sole"][walking, 2]).max() < 0.02
    # the swing sole: the stance foot's partner, off the stance sole, near its reference
    assert np.linalg.norm(z["swing_foot"] - z["stance_sole"], axis=1)[walking].min() > 0.1
    assert np.linalg.norm(z["swing_foot"] - z["swing_ref"], axis=1)[walking].mean() < 0.05
    np.testing.assert_allclose(z["tau"][-1], tel.tau)
    # touchdowns: the episode's steps are the controller's, each with its S2S models
    assert len(episode.steps) == len(walker.steps) >= 1
    assert z["step_t"].shape == (len(episode.steps),) and z["step_theta_sagittal"].shape == (len(episode.steps), 8)
    assert all(s.theta_sagittal is not None and s.theta_lateral is not None for s in episode.steps)
    # the velocity bias came in through update(), ramped in from the start of the walk
    np.testing.assert_allclose(walker.velocity_bias, [0.2, 0.0])
    report = walker.diagnostics()
    assert report["qp_failures"] == walker.qp_failures == 0 and report["steps"] == len(walker.steps)


def test_one_tick_and_a_standing_episode():
    robot = robots.load("cassie")
    sim = backends.make("mujoco", robot)
    ctrl = StandingController(robot)
    q0 = ctrl.equilibrium_configuration(robot.q_stand)
    sim.reset(q0)
    ctrl.start(q0)
    episode = Episode(robot, sim, ctrl, ComDip(0.05, 0.02, period=0.2), fall=standing_falls(q0[2]))
    tick = episode.tick()
    assert isinstance(tick, Tick) and tick.t == 0.0 and tick.foot_force is None  # standing reads no contacts
    assert tick.state.t == pytest.approx(sim.control_dt) and tick.output.tau.shape == (robot.nu,)
    assert tick.control_s > 0 and tick.step_s > 0 and episode.ticks == 1
    series = TimeSeries()
    episode.recorder, episode.record = series, lambda s, k: s.add(t=k.t, com_ref=k.telemetry.com_ref)
    episode.run(0.3)
    assert episode.ticks == 301 and series.rows("t") == 300 and not episode.fell
    dip = series.column("com_ref")[:, 2] - ctrl.com0[2]
    assert dip.min() == pytest.approx(-0.02, abs=1e-3) and dip[0] == 0.0  # the COM command went down and back
    sim.close()
