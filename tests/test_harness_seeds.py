"""harness.seeds: --seed 0 is the nominal run, --seed N > 0 a launch velocity and sensor noise from N."""

import numpy as np
import pytest

import backends
import robots
from harness import seeds
from robots.spatial import quat_to_matrix


def test_seed_zero_is_nominal_and_others_are_reproducible():
    assert seeds.draw(0) is None
    a, b, c = seeds.draw(7), seeds.draw(7), seeds.draw(8)
    assert a == b and a != c
    for s in (a, c):
        assert all(abs(v) <= seeds.LAUNCH_VELOCITY for v in s.launch_velocity)
        ranges = robots.RandomizationRanges()
        assert 0 <= s.q_noise <= ranges.q_noise and 0 <= s.v_noise <= ranges.v_noise
    with pytest.raises(ValueError, match="--seed"):
        seeds.draw(2**32)


def test_reset_gives_the_launch_velocity_in_the_world_and_noise():
    robot = robots.load("cassie")
    run_seed = seeds.draw(5)
    q0 = robot.q_stand.copy()
    with backends.make("mujoco", robot) as sim:
        seeds.reset(sim, q0, run_seed)
        true = sim.state()
        world_v = quat_to_matrix(true.q[3:7]) @ true.v[:3]
        np.testing.assert_allclose(world_v[:2], run_seed.launch_velocity, atol=1e-9)
        measured = sim.measured_state()
        assert 0 < np.max(np.abs(measured.v - true.v)) < 10 * run_seed.v_noise + 1e-12
        seeds.reset(sim, q0, None)  # the nominal run: at rest (the noise stream stays the seed's)
        assert np.all(sim.state().v == 0)
