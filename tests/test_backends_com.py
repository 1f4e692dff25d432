"""Backend.com(): the plant's own centre of mass, in both engines."""

import numpy as np
import pinocchio as pin
import pytest

import backends
import robots


@pytest.mark.parametrize("engine", ["mujoco", "pybullet"])
def test_com_is_the_plants_own(engine):
    nominal = robots.load("cassie")
    heavy = robots.load("cassie", payload_mass=10.0)  # a box on the pelvis the controller does not know
    for plant in (nominal, heavy):
        with backends.make(engine, plant) as sim:
            sim.reset(plant.q_stand)
            for _ in range(5):
                sim.step(np.zeros(plant.nu))
            q = sim.state().q
            com = sim.com()
            assert com.shape == (3,)
            expected = pin.centerOfMass(plant.model, plant.model.createData(), q)
            np.testing.assert_allclose(com, expected, atol=1e-6)
    # the payload moves the plant's COM, not the nominal model's
    model_com = pin.centerOfMass(nominal.model, nominal.model.createData(), q)
    assert abs(com[2] - model_com[2]) > 5e-3
