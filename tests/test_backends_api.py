"""backends: the interface itself on both real engines (state round trip, bias, saturation,
determinism, disturbance helpers, bad input). Fast: no test here simulates more than 0.3 s."""

import mujoco
import numpy as np
import pybullet as pb
import pytest

import backends
from backends.base import quat_to_matrix

ENGINES = ("mujoco", "pybullet")


@pytest.fixture(scope="module", params=ENGINES)
def sim(request, cassie):
    with backends.make(request.param, cassie) as s:
        yield s


@pytest.fixture(scope="module")
def random_states(cassie):
    rng = np.random.default_rng(7)
    return [(cassie.random_configuration(rng), rng.normal(0.0, 1.0, cassie.model.nv)) for _ in range(5)]


def same_rotation(qa, qb):
    return np.abs(quat_to_matrix(qa) - quat_to_matrix(qb)).max()


# ---------------------------------------------------------------- make
def test_available_and_unknown_name(cassie):
    assert backends.available() == ["mujoco", "pybullet"]
    with pytest.raises(ValueError, match="unknown backend 'gazebo'.*mujoco, pybullet"):
        backends.make("gazebo", cassie)


@pytest.mark.parametrize("kwargs, word", [
    ({"sim_dt": 0.0}, "sim_dt"),
    ({"sim_dt": -1e-3}, "sim_dt"),
    ({"control_dt": 0.0}, "control_dt"),
    ({"control_dt": 0.0012}, "control_dt"),          # not a multiple of 0.0005
    ({"control_dt": 0.0002}, "control_dt"),          # shorter than sim_dt
    ({"sim_dt": float("nan")}, "sim_dt"),
    ({"slope": 2.0}, "slope"),
    ({"slope": float("inf")}, "slope"),
    ({"slope_axis": "z"}, "slope_axis"),
    ({"friction": 0.0}, "friction"),
    ({"friction": "high"}, "friction"),
    ({"gravity": "yes"}, "gravity"),
    ({"fixed_base": 1}, "fixed_base"),
])
def test_bad_settings_name_the_value(cassie, kwargs, word):
    for name in ENGINES:
        with pytest.raises(ValueError, match=word):
            backends.make(name, cassie, **kwargs)


def test_bad_robot_and_engine_options(cassie):
    with pytest.raises(ValueError, match="RobotModel"):
        backends.make("mujoco", "cassie")
    with pytest.raises(ValueError, match="armature"):
        backends.make("pybullet", cassie, armature="magic")
    with pytest.raises(ValueError, match="engine option"):
        backends.make("mujoco", cassie, solver_iterations=10)


def test_control_dt_substeps(cassie):
    with backends.make("mujoco", cassie, control_dt=0.002, sim_dt=0.0005) as s:
        assert s.config.substeps == 4
        s.step(np.zeros(s.nu))
        assert s.time == pytest.approx(0.002, abs=1e-15)
        assert s.data.time == pytest.approx(0.002, abs=1e-15)
        assert s.model.opt.timestep == 0.0005


# ---------------------------------------------------------------- state
def test_reset_default_is_standing_at_rest(sim, cassie):
    sim.reset()
    s = sim.state()
    assert s.t == 0.0 and sim.time == 0.0
    np.testing.assert_allclose(s.q, cassie.q_stand, atol=1e-12)
    np.testing.assert_allclose(s.v, 0.0, atol=1e-12)
    assert s.q.shape == (cassie.model.nq,) and s.v.shape == (cassie.model.nv,)


def test_state_round_trip(sim, random_states):
    """reset(q, v) then state() gives q, v back (random loop-closed q, random v)."""
    worst_q = worst_v = 0.0
    for q, v in random_states:
        sim.reset(q, v)
        s = sim.state()
        assert same_rotation(s.q[3:7], q[3:7]) <= 1e-12
        worst_q = max(worst_q, np.abs(s.q - q).max())
        worst_v = max(worst_v, np.abs(s.v - v).max())
    print(f"{sim.name}: round trip max |dq| {worst_q:.1e}, |dv| {worst_v:.1e}")
    assert worst_q <= 1e-12
    assert worst_v <= 1e-12


def test_fixed_base_round_trip(cassie, random_states):
    q, v = random_states[0]
    v = v.copy()
    v[:6] = 0.0
    for name in ENGINES:
        with backends.make(name, cassie, fixed_base=True) as s:
            s.reset(q, v)
            st = s.state()
            np.testing.assert_allclose(st.q, q, atol=1e-12)
            np.testing.assert_allclose(st.v, v, atol=1e-12)
            for _ in range(20):
                s.step(np.zeros(s.nu))
            st = s.state()
            np.testing.assert_allclose(st.q[:7], q[:7], atol=1e-12)   # the base does not move
            assert np.all(st.v[:6] == 0.0)
            with pytest.raises(ValueError, match="fixed_base"):
                s.reset(q, np.ones(cassie.model.nv))


def test_velocity_semantics_against_finite_differences(sim, cassie, random_states):
    """v[:3] is the pelvis origin velocity in the pelvis frame: integrate it and compare positions."""
    import pinocchio as pin

    q, v = random_states[1]
    sim.reset(q, v)
    s0 = sim.state()
    sim.step(np.zeros(sim.nu))
    s1 = sim.state()
    dq = pin.difference(cassie.model, s0.q, s1.q) / sim.control_dt  # local-frame twist rate
    vm = 0.5 * (s0.v + s1.v)
    assert np.abs(dq[:6] - vm[:6]).max() <= 0.05 * (1.0 + np.abs(vm[:6]).max())


def test_measured_state_adds_exactly_the_bias(sim, random_states):
    q, v = random_states[2]
    sim.reset(q, v)
    bias = np.array([0.4, 0.0, 0.0])
    sim.set_velocity_bias(bias)
    try:
        true, meas = sim.state(), sim.measured_state()
        rot = quat_to_matrix(true.q[3:7])
        np.testing.assert_allclose(rot @ (meas.v[:3] - true.v[:3]), bias, atol=1e-12)
        np.testing.assert_array_equal(meas.q, true.q)
        np.testing.assert_array_equal(meas.v[3:], true.v[3:])
        np.testing.assert_array_equal(sim.state().v, true.v)     # the true state is untouched
    finally:
        sim.set_velocity_bias(None)
    np.testing.assert_array_equal(sim.measured_state().v, sim.state().v)


# ---------------------------------------------------------------- torques
def test_torques_saturate_and_are_counted(sim, cassie):
    lim = cassie.torque_limit
    sim.reset()
    sim.step(0.5 * lim)
    assert sim.saturation_count == 0 and not sim.saturated.any()
    sim.reset()
    tau = lim * np.where(np.arange(sim.nu) % 2 == 0, 3.0, -3.0)
    sim.step(tau)
    np.testing.assert_array_equal(sim.applied_torque, np.clip(tau, -lim, lim))
    assert sim.saturation_count == sim.nu and sim.saturated.all()
    over = sim.state()
    sim.reset()
    sim.step(np.clip(tau, -lim, lim))
    at_limit = sim.state()
    np.testing.assert_array_equal(over.q, at_limit.q)   # clipped torque == torque at the limit
    assert sim.saturation_count == 0                    # reset clears the count


def test_mujoco_ctrl_is_tau_over_gear(cassie):
    with backends.make("mujoco", cassie) as s:
        tau = 0.3 * cassie.torque_limit
        s.step(tau)
        for a, t in zip(cassie.description.actuators, tau):
            aid = mujoco.mj_name2id(s.model, mujoco.mjtObj.mjOBJ_ACTUATOR, a.name)
            assert s.data.ctrl[aid] == pytest.approx(t / a.gear, rel=1e-15)


@pytest.mark.parametrize("bad, word", [
    (np.zeros(9), r"tau must have shape \(10,\)"),
    (np.zeros((10, 1)), r"tau must have shape \(10,\)"),
    (np.r_[np.zeros(9), np.nan], "non-finite.*9"),
    (np.r_[np.inf, np.zeros(9)], "non-finite.*0"),
    ("torques", "tau must be"),
])
def test_bad_torques(sim, bad, word):
    with pytest.raises(ValueError, match=word):
        sim.step(bad)


def test_bad_reset_and_disturbance_input(sim, cassie):
    q = cassie.q_stand.copy()
    with pytest.raises(ValueError, match=r"q must have shape \(31,\)"):
        sim.reset(q[:-1])
    with pytest.raises(ValueError, match=r"v must have shape \(30,\)"):
        sim.reset(q, np.zeros(31))
    bad_quat = q.copy()
    bad_quat[3:7] = [0, 0, 0, 2.0]
    with pytest.raises(ValueError, match="unit quaternion"):
        sim.reset(bad_quat)
    nan_q = q.copy()
    nan_q[10] = np.nan
    with pytest.raises(ValueError, match="q has non-finite"):
        sim.reset(nan_q)
    with pytest.raises(ValueError, match=r"force must have shape \(3,\)"):
        sim.set_external_force([1.0, 2.0])
    with pytest.raises(ValueError, match="external force profile value"):
        sim.set_external_force(lambda t: np.zeros(2))
    with pytest.raises(ValueError, match="velocity bias"):
        sim.set_velocity_bias([0.4, 0.0])
    with pytest.raises(ValueError, match="velocity bias must be finite"):
        sim.set_velocity_bias([np.nan, 0.0, 0.0])
    sim.reset()


def test_force_profile_failing_mid_run_is_reported(cassie):
    with backends.make("mujoco", cassie) as s:
        s.set_external_force(lambda t: np.zeros(3) if t < 0.002 else np.array([np.nan, 0, 0]))
        s.step(np.zeros(s.nu))
        s.step(np.zeros(s.nu))
        with pytest.raises(ValueError, match="external force at t=0.002"):
            s.step(np.zeros(s.nu))


def test_foot_normal_forces_are_the_sums_of_the_contacts(sim, cassie):
    """The engine's fast foot sums (MuJoCo) are contacts()'s own figures, bit for bit."""
    sim.reset()
    for _ in range(60):  # standing, falling onto the feet
        sim.step(np.zeros(cassie.nu))
        contacts = sim.contacts()
        want = {f: sum(contacts[c].normal_force for c in names) for f, names in cassie.feet.items()}
        assert sim.foot_normal_forces(cassie.feet) == want
    assert min(want.values()) > 10.0  # (both feet on the floor: sums of real contacts compared)


def test_closed_backend_refuses_work(cassie):
    for name in ENGINES:
        s = backends.make(name, cassie)
        s.close()
        s.close()   # idempotent
        with pytest.raises(RuntimeError, match="closed"):
            s.step(np.zeros(s.nu))
        with pytest.raises(RuntimeError, match="closed"):
            s.state()


# ---------------------------------------------------------------- disturbances
def test_ramp_and_pulse_helpers():
    r = backends.ramp([100.0, 0.0, 0.0], duration=0.5)
    np.testing.assert_allclose(r(-0.1), 0.0)
    np.testing.assert_allclose(r(0.25), [50.0, 0.0, 0.0])
    np.testing.assert_allclose(r(3.0), [100.0, 0.0, 0.0])
    late = backends.ramp([0.0, 10.0, 0.0], duration=1.0, start=2.0, hold=0.5)
    np.testing.assert_allclose(late(2.5), [0, 5, 0])
    np.testing.assert_allclose(late(3.2), [0, 10, 0])
    np.testing.assert_allclose(late(3.6), 0.0)
    p = backends.pulse([0.0, 0.0, 30.0], start=1.0, duration=0.1)
    assert p(0.99)[2] == 0.0 and p(1.0)[2] == 30.0 and p(1.0999)[2] == 30.0 and p(1.1)[2] == 0.0
    with pytest.raises(ValueError, match="duration"):
        backends.ramp([1, 0, 0], duration=-1.0)
    with pytest.raises(ValueError, match="start"):
        backends.ramp([1, 0, 0], duration=1.0, start=float("nan"))
    with pytest.raises(ValueError, match="pulse duration"):
        backends.pulse([1, 0, 0], start=0.0, duration=0.0)


def test_force_profile_sees_backend_time_and_reset_restarts_it(sim):
    seen = []

    def profile(t):
        seen.append(t)
        return np.zeros(3)

    sim.reset()
    sim.set_external_force(profile)
    seen.clear()
    for _ in range(3):
        sim.step(np.zeros(sim.nu))
    np.testing.assert_allclose(seen, np.arange(6) * sim.sim_dt, atol=1e-15)  # every substep
    sim.reset()
    seen.clear()
    sim.step(np.zeros(sim.nu))
    assert seen[0] == 0.0
    sim.set_external_force(None)
    np.testing.assert_array_equal(sim.applied_external_force, 0.0)


def test_floor_orientation_matches_the_setting(cassie):
    for axis, normal in (("y", [np.sin(0.1), 0.0, np.cos(0.1)]), ("x", [0.0, -np.sin(0.1), np.cos(0.1)])):
        with backends.make("mujoco", cassie, slope=0.1, slope_axis=axis) as s:
            np.testing.assert_allclose(s.config.floor_normal, normal, atol=1e-15)
            point = np.array([0.7, -0.4, s.config.floor_height(0.7, -0.4)])
            assert abs(point @ s.config.floor_normal) < 1e-15  # on the plane through the origin
            gid = mujoco.mj_name2id(s.model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
            np.testing.assert_allclose(s.data.geom_xmat[gid].reshape(3, 3)[:, 2], normal, atol=1e-12)
        with backends.make("pybullet", cassie, slope=0.1, slope_axis=axis) as s:
            orn = pb.getBasePositionAndOrientation(s.floor, physicsClientId=s.client)[1]
            np.testing.assert_allclose(quat_to_matrix(np.asarray(orn))[:, 2], normal, atol=1e-12)


# ---------------------------------------------------------------- determinism
def _run(s, cassie, steps=300):
    rng = np.random.default_rng(0)
    q = cassie.q_stand.copy()
    q[2] += 0.05
    s.reset(q)
    s.set_external_force(backends.ramp([40.0, -20.0, 0.0], duration=0.1))
    out = []
    for _ in range(steps):
        s.step(rng.uniform(-0.3, 0.3, s.nu) * cassie.torque_limit)
        st = s.state()
        out.append(np.concatenate([st.q, st.v, [s.total_normal_force()]]))
    s.set_external_force(None)
    return np.array(out)


def test_runs_are_deterministic(cassie):
    """Same inputs -> same trajectory: twice on one backend (after reset) and on a fresh one."""
    for name, tol in (("mujoco", 0.0), ("pybullet", 1e-12)):
        with backends.make(name, cassie) as a:
            first = _run(a, cassie)
            second = _run(a, cassie)
        with backends.make(name, cassie) as b:
            third = _run(b, cassie)
        assert np.isfinite(first).all()
        print(f"{name}: determinism max diff {np.abs(first - second).max():.1e} / {np.abs(first - third).max():.1e}")
        if tol == 0.0:
            np.testing.assert_array_equal(first, second)
            np.testing.assert_array_equal(first, third)
        else:
            assert np.abs(first - second).max() <= tol
            assert np.abs(first - third).max() <= tol
