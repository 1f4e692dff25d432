"""Randomized plants: reproducible from a seed, different from the model by exactly what was asked."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

import backends
import robots
from robots.randomize import FACTORS, RandomizationRanges, draw_plant


@pytest.fixture(scope="module")
def desc(cassie):
    return cassie.description


def test_same_seed_same_plant_other_seed_other_plant(desc):
    a, b = draw_plant(5, desc), draw_plant(5, desc)
    assert a == b and repr(a) == repr(b)
    assert draw_plant(6, desc) != a
    assert set(a.factors) == set(FACTORS)


def test_a_factor_alone_is_that_part_of_all(desc):
    full = draw_plant(3, desc)
    mass = draw_plant(3, desc, factors=["mass"])
    assert mass.link_scale == full.link_scale
    assert mass.com_offset == () and mass.motor_strength == () and mass.floor_friction is None
    lat = draw_plant(3, desc, factors="latency,motors")
    assert lat.latency_ticks == full.latency_ticks and lat.motor_strength == full.motor_strength
    assert lat.link_scale == ()


def test_draw_stays_within_the_ranges(desc):
    r = RandomizationRanges()
    for seed in range(10):
        d = draw_plant(seed, desc)
        assert all(1 - r.mass <= k <= 1 + r.mass for _, k in d.link_scale)
        assert all(abs(x) <= r.com for _, off in d.com_offset for x in off)
        assert all(1 - r.motors <= k <= 1 + r.motors for k in d.motor_strength)
        assert r.floor_friction[0] <= d.floor_friction <= r.floor_friction[1]
        assert 0 <= d.latency_ticks <= r.latency
        assert d.cone in ("elliptic", "pyramidal")
        assert all(np.linalg.norm(s) <= r.contact_shift * np.sqrt(2) + 1e-12 for _, s in d.contact_shift)


def test_mass_only_plant_differs_from_the_model_in_masses_only(cassie):
    draw = draw_plant(2, cassie.description, factors=["mass"])
    plant = robots.load("cassie", plant=draw)
    assert plant.plant is draw and plant.name == "cassie+plant2-mass"
    scale = dict(draw.link_scale)
    for b_model, b_plant in zip(cassie.description.bodies, plant.description.bodies):
        k = scale.get(b_model.name, 1.0)
        assert b_plant.inertial.mass == pytest.approx(k * b_model.inertial.mass)
        np.testing.assert_allclose(b_plant.inertial.com, b_model.inertial.com)
        assert b_plant.joint.stiffness == b_model.joint.stiffness
    assert plant.total_mass != pytest.approx(cassie.total_mass, abs=0.05)
    for c_model, c_plant in zip(cassie.contacts, plant.contacts):
        np.testing.assert_array_equal(c_model.point, c_plant.point)


def test_contacts_springs_and_friction_reach_the_engine_files(cassie):
    draw = draw_plant(1, cassie.description, factors=["contacts", "springs", "joint_friction", "loop_compliance",
                                                      "contact_softness", "self_collision"],
                      ranges=RandomizationRanges(self_collision=1.0))
    plant = robots.load("cassie", plant=draw)
    shift = dict(draw.contact_shift)
    moved = [np.linalg.norm(cp.point - cm.point) for cm, cp in zip(cassie.contacts, plant.contacts)]
    assert max(moved) > 1e-3 and all(m < 0.05 for m in moved)
    assert set(shift) == {c.name for c in cassie.contacts}
    root = ET.parse(plant.mjcf_path).getroot()
    assert root.find("option").get("cone") == draw.cone
    assert float(root.find("equality/connect").get("solref").split()[0]) == pytest.approx(draw.loop_timeconst)
    toe = root.find(".//geom[@name='left-toe']")
    assert toe.get("solref") is not None and toe.get("conaffinity") != "0"  # collides with the other leg
    knee = root.find(".//joint[@name='left-knee-op']")
    assert float(knee.get("frictionloss")) == pytest.approx(dict(draw.joint_friction)["left-knee-op"], rel=1e-5)
    k_model = {j.name: j.stiffness for j in cassie.description.springs}
    for j, ks, _ in draw.spring_scale:
        assert next(s for s in plant.description.springs if s.name == j).stiffness == pytest.approx(ks * k_model[j])


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_motor_strength_and_latency_act_in_the_backend(cassie, engine):
    draw = draw_plant(0, cassie.description, factors=["motors", "latency"], ranges=RandomizationRanges(latency=2))
    draw = type(draw)(**{**draw.__dict__, "latency_ticks": 2})
    plant = robots.load("cassie", plant=draw)
    with backends.make(engine, plant, gravity=False, fixed_base=True) as sim:
        tau = np.full(sim.nu, 5.0)
        seen = []
        for _ in range(3):
            sim.step(tau)
            seen.append(sim.applied_torque)
        np.testing.assert_array_equal(seen[0], 0.0)
        np.testing.assert_array_equal(seen[1], 0.0)
        np.testing.assert_allclose(seen[2], 5.0 * np.asarray(draw.motor_strength))


def test_sensor_noise_and_imu_bias_are_reproducible_and_leave_the_truth_alone(cassie):
    draw = draw_plant(4, cassie.description, factors=["sensor_noise", "imu_bias"])
    plant = robots.load("cassie", plant=draw)
    with backends.make("mujoco", plant) as sim:
        true = sim.state()
        m1 = sim.measured_state()
        sim.reset()
        m2 = sim.measured_state()
        np.testing.assert_array_equal(m1.q, m2.q)  # the noise stream restarts at reset
        assert np.linalg.norm(m1.q[3:7]) == pytest.approx(1.0)
        assert 0 < np.abs(m1.v - true.v).max() < 6 * draw.v_noise + abs(np.array(draw.gyro_bias)).max()
        np.testing.assert_array_equal(sim.state().q, true.q)


def test_floor_friction_of_the_plant_is_the_backend_default(cassie):
    draw = draw_plant(8, cassie.description, factors=["floor_friction"])
    plant = robots.load("cassie", plant=draw)
    with backends.make("mujoco", plant) as sim:
        assert sim.config.friction == pytest.approx(draw.floor_friction)
    with backends.make("mujoco", plant, friction=0.9) as sim:
        assert sim.config.friction == 0.9


def test_bad_draws_are_refused(cassie):
    with pytest.raises(ValueError, match="unknown plant factor"):
        draw_plant(0, cassie.description, factors=["mass", "wind"])
    with pytest.raises(ValueError, match="seed"):
        draw_plant(-1, cassie.description)
    with pytest.raises(ValueError, match="mass"):
        RandomizationRanges(mass=float("nan"))
    with pytest.raises(ValueError, match="floor_friction"):
        RandomizationRanges(floor_friction=(1.2, 0.5))
    with pytest.raises(ValueError, match="plant must be a robots.PlantDraw"):
        robots.load("cassie", plant="plant3")
    with pytest.raises(ValueError, match="payload_mass"):
        robots.load("cassie", payload_mass=float("nan"))
