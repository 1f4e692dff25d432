"""backends: the physics and the paper's disturbances mean the same on MuJoCo and PyBullet.

Passive drops (zero torque) from 5 cm: Cassie collapses onto its body shells and comes to
rest within about 1.5 s (MuJoCo and PyBullet, measured); with the 10 kg payload it rocks
longer (PyBullet: at rest by about 2.8 s). The drops run 3.0 s (nominal and payload, so the
two compare at the same time) and 2.0 s (slope), each once per engine (module fixtures).
"""

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

import backends
import robots

ENGINES = ("mujoco", "pybullet")
G = 9.81
DROP = 0.05


@dataclass
class Drop:
    robot: robots.RobotModel
    worst_loop: float
    finite: bool
    q: np.ndarray
    v: np.ndarray
    normal_force: float            # total over all robot-floor contacts, end of run
    normal_force_mean: float       # mean over the last 0.1 s
    contact_force: np.ndarray      # (3,) total force on the robot, end of run
    floor_contacts: list
    foot_contacts: dict


def drop(name, robot, duration, **kwargs) -> Drop:
    """Zero-torque drop from DROP m above the standing pose for ``duration`` s."""
    with backends.make(name, robot, **kwargs) as sim:
        q = robot.q_stand.copy()
        q[2] += DROP
        sim.reset(q)
        n = int(round(duration / sim.control_dt))
        worst, finite, fn = 0.0, True, []
        for k in range(n):
            sim.step(np.zeros(sim.nu))
            if k % 10 == 0:
                s = sim.state()
                finite &= bool(np.isfinite(s.q).all() and np.isfinite(s.v).all())
                worst = max(worst, float(np.abs(robot.loop_residual(s.q)).max()))
            if k >= n - 100:
                fn.append(sim.total_normal_force())
        s = sim.state()
        return Drop(robot, worst, finite, s.q, s.v, fn[-1], float(np.mean(fn)), sim.total_contact_force(),
                    sim.floor_contacts(), sim.contacts())


@pytest.fixture(scope="module")
def heavy():
    return robots.load("cassie", payload_mass=10.0)


@pytest.fixture(scope="module", params=["mujoco", pytest.param("pybullet", marks=pytest.mark.slow)])
def engine(request):
    """(PyBullet's drops take about 5 s each here: slow; MuJoCo's about 1 s.)"""
    return request.param


DROP_TIME = 3.0


@pytest.fixture(scope="module")
def nominal_drop(engine, cassie):
    return drop(engine, cassie, DROP_TIME)


@pytest.fixture(scope="module")
def payload_drop(engine, heavy):
    return drop(engine, heavy, DROP_TIME)


@pytest.fixture(scope="module")
def slope_drop(engine, cassie):
    return drop(engine, cassie, 2.0, slope=0.1)


def com_velocity(robot, q, v):
    pin.centerOfMass(robot.model, robot.data, q, v)
    return robot.data.vcom[0].copy()


def at_rest(d: Drop, tol=0.05):
    return np.abs(com_velocity(d.robot, d.q, d.v)).max() <= tol and np.abs(d.v[:6]).max() <= tol


# ---------------------------------------------------------------- passive drop
def test_passive_drop_comes_to_rest_on_the_floor(engine, nominal_drop):
    d = nominal_drop
    mg = d.robot.total_mass * G
    print(f"{engine}: drop {DROP_TIME} s: loops {d.worst_loop * 1e3:.3f} mm, base z {d.q[2]:.3f} m, "
          f"|v_base| {np.abs(d.v[:6]).max():.4f}, sum Fn {d.normal_force:.2f} N (m g {mg:.2f} N), "
          f"{len(d.floor_contacts)} contacts on {sorted({c.body for c in d.floor_contacts})}")
    assert d.finite
    assert d.worst_loop <= 1e-3
    assert d.q[2] < d.robot.q_stand[2] - 0.5, "without torques Cassie collapses"
    assert at_rest(d)
    assert d.normal_force == pytest.approx(mg, rel=0.05)
    assert d.normal_force_mean == pytest.approx(mg, rel=0.05)
    np.testing.assert_allclose(d.contact_force, [0.0, 0.0, mg], atol=0.05 * mg)
    assert any(c.point is None for c in d.floor_contacts), "the collapsed robot rests on body shells too"


def test_contact_points_report_consistent_forces(engine, nominal_drop):
    d = nominal_drop
    assert set(d.foot_contacts) == {c.name for c in d.robot.contacts}
    for name, c in d.foot_contacts.items():
        assert c.force.shape == (3,) and c.normal.shape == (3,)
        assert c.active == (c.normal_force > 0)
        if c.active:
            assert c.normal @ c.force == pytest.approx(c.normal_force, rel=1e-6, abs=1e-9)
            assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-9)
        else:
            assert c.normal_force == 0.0 and not c.force.any()
    per_point = sum(c.normal_force for c in d.foot_contacts.values())
    shells = sum(c.normal_force for c in d.floor_contacts if c.point is None)
    assert per_point + shells == pytest.approx(d.normal_force, rel=1e-9)


# ---------------------------------------------------------------- payload
def test_payload_raises_resting_normal_force_by_its_weight(engine, nominal_drop, payload_drop):
    rise = payload_drop.normal_force - nominal_drop.normal_force
    rise_mean = payload_drop.normal_force_mean - nominal_drop.normal_force_mean
    print(f"{engine}: 10 kg payload raises sum Fn by {rise:.2f} N (mean last 0.1 s {rise_mean:.2f} N; "
          f"expected {10 * G:.2f} N)")
    assert payload_drop.finite and payload_drop.worst_loop <= 1e-3
    assert at_rest(payload_drop)
    assert rise == pytest.approx(10 * G, rel=0.05)
    assert rise_mean == pytest.approx(10 * G, rel=0.05)


def test_payload_and_leg_scale_reach_the_engines(heavy):
    legs = robots.load("cassie", leg_mass_scale=2.5)
    for name in ENGINES:
        for robot in (heavy, legs):
            with backends.make(name, robot, gravity=False) as sim:
                if name == "mujoco":
                    mass = float(sim.model.body_mass.sum())
                else:
                    import pybullet as pb

                    mass = sum(pb.getDynamicsInfo(sim.body, i, physicsClientId=sim.client)[0]
                               for i in range(-1, pb.getNumJoints(sim.body, physicsClientId=sim.client)))
                # PyBullet's motor rotors weigh 0.1 g each, 20 of them (backends._rotors.ROTOR_MASS)
                assert mass == pytest.approx(robot.total_mass, abs=3e-3)


# ---------------------------------------------------------------- slope
def test_slope_tilts_the_resting_contact_normal(engine, slope_drop):
    d = slope_drop
    mg = d.robot.total_mass * G
    tilts = [np.arccos(np.clip(c.normal[2], -1, 1)) for c in d.floor_contacts if c.normal_force > 0]
    fn_cos = mg * np.cos(0.1)
    print(f"{engine}: slope 0.1 rad: normal tilt {min(tilts):.6f}..{max(tilts):.6f} rad over {len(tilts)} contacts, "
          f"sum Fn {d.normal_force:.2f} N (m g cos 0.1 = {fn_cos:.2f}), total force {d.contact_force.round(2)}")
    assert d.finite and d.worst_loop <= 1e-3
    assert at_rest(d)
    assert tilts and np.allclose(tilts, 0.1, atol=1e-6)
    for c in d.floor_contacts:
        if c.normal_force > 0:
            assert c.normal[1] == pytest.approx(0.0, abs=1e-9)   # tilted about world y
    active = [c for c in d.foot_contacts.values() if c.active]
    for c in active:
        assert np.arccos(c.normal[2]) == pytest.approx(0.1, abs=1e-6)
    assert d.normal_force == pytest.approx(fn_cos, rel=0.05)
    np.testing.assert_allclose(d.contact_force, [0.0, 0.0, mg], atol=0.05 * mg)   # friction holds it


# ---------------------------------------------------------------- external force
@pytest.mark.parametrize("profile", ["constant", "ramp"])
def test_force_on_floating_pelvis_accelerates_the_com(cassie, profile):
    """Gravity off, robot floating: F on the pelvis gives a COM acceleration F / m, in both engines."""
    force = np.array([80.0, 60.0, 0.0])            # |F| = 100 N, horizontal
    duration = 0.2
    results = {}
    for name in ENGINES:
        with backends.make(name, cassie, gravity=False) as sim:
            q = cassie.q_stand.copy()
            q[2] += 0.5
            sim.reset(q)
            sim.set_external_force(force if profile == "constant" else backends.ramp(force, duration))
            for _ in range(int(round(duration / sim.control_dt))):
                sim.step(np.zeros(sim.nu))
            s = sim.state()
            assert not sim.floor_contacts()
            np.testing.assert_allclose(sim.applied_external_force,
                                       force if profile == "constant" else force * (duration - sim.sim_dt) / duration)
            vcom = com_velocity(cassie, s.q, s.v)
        mean_force = force if profile == "constant" else 0.5 * force
        acc = vcom / duration
        expected = mean_force / cassie.total_mass
        results[name] = acc
        err = np.linalg.norm(acc - expected) / np.linalg.norm(expected)
        print(f"{name} {profile}: COM acceleration {acc.round(4)} m/s^2, F/m {expected.round(4)}, error {err:.2%}")
        assert err <= 0.02
    assert np.linalg.norm(results["mujoco"] - results["pybullet"]) <= 0.02 * np.linalg.norm(results["mujoco"])


# ---------------------------------------------------------------- friction
def test_friction_setting_decides_whether_a_push_slides_the_robot(engine, nominal_drop, cassie):
    """From rest on its shells, a horizontal push of 0.5 m g: slides with friction 0.3, holds with 1.0.

    Sliding COM acceleration is about F/m - mu g = 1.96 m/s^2 (measured 2.3 in both engines:
    the push also tips the robot, which unloads the contacts a little).
    """
    mg = cassie.total_mass * G
    acc = {}
    for mu in (0.3, 1.0):
        with backends.make(engine, cassie, friction=mu) as sim:
            sim.reset(nominal_drop.q, nominal_drop.v)
            for _ in range(50):
                sim.step(np.zeros(sim.nu))
            sim.set_external_force([0.5 * mg, 0.0, 0.0])
            s0 = sim.state()
            v0 = com_velocity(cassie, s0.q, s0.v)
            for _ in range(200):
                sim.step(np.zeros(sim.nu))
            s = sim.state()
            acc[mu] = (com_velocity(cassie, s.q, s.v)[0] - v0[0]) / 0.2
    print(f"{engine}: push 0.5 m g: COM acceleration {acc[0.3]:.2f} m/s^2 with friction 0.3 "
          f"(F/m - mu g = {0.2 * G:.2f}), {acc[1.0]:.3f} m/s^2 with friction 1.0")
    assert 1.5 <= acc[0.3] <= 2.8
    assert abs(acc[1.0]) <= 0.3
