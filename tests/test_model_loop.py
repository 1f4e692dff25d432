"""The engine-free closed loop (tests/model_plant.py): the whole-body controller and the
planners on the controller's own model, no simulator.

On its own model the QP's tasks are the only thing between the command and the motion, so the
figures here are the low level's and the planners' alone: Cassie stands still and dips its COM
as asked, and walks with every QP solved, its COM height within 3 mm of the gait's, each
swing foot landing within 1 cm of the planned step, the pelvis within 1 deg. The one mismatch
left is the planner's: H-LIP is not the full model, and misses 0.5 m/s by about 0.12 m/s;
adaptive-state learns the model's step-to-step map and tracks it within 0.03 m/s (the paper's
claim, measured without any engine: 0.382 and 0.492 m/s over the last 2 s of these 8-s runs
when this file was written).
"""

import numpy as np
import pinocchio as pin
import pytest
from model_plant import ModelPlant, run_closed_loop

from robots import spatial
from walking import StandingController, make_walking_controller
from walking.gaits import walking_config

DT = 0.001


def walk(cassie, controller: str, duration: float = 8.0):
    ctrl = make_walking_controller(cassie, walking_config("cassie", controller=controller))
    plant, outs = run_closed_loop(cassie, ctrl, lambda t: (0.5 if t > 2.0 else 0.0, 0.0), duration, dt=DT)
    return ctrl, plant, outs


@pytest.fixture(scope="module")
def walks(cassie):
    return {name: walk(cassie, name) for name in ("hlip", "adaptive-state")}


def com_velocity(outs, t_from: float) -> np.ndarray:
    com = np.array([o.telemetry.com for o in outs])
    k = int(round(t_from / DT))
    return (com[-1, :2] - com[k, :2]) / ((len(outs) - 1 - k) * DT)


def test_the_plant_lands_a_foot_with_a_plastic_impact(cassie):
    """A foot that reaches the ground stops there (and the loops hold); one in the air does not."""
    q = StandingController(cassie).equilibrium_configuration(cassie.q_stand)
    plant = ModelPlant(cassie, q, dt=DT)
    assert plant.in_contact == {"left": True, "right": True}
    assert plant.foot_force() == {"left": 300.0, "right": 300.0}
    plant.in_contact["left"] = False  # as if it had been in the air: it lands at once
    plant.v[:] = 0.0
    plant.v[2] = -0.3  # the whole robot falls at 0.3 m/s onto its feet
    plant.land()
    assert plant.impacts == 1 and plant.in_contact["left"]
    pin_frames = [plant._frames[p] for pts in cassie.feet.values() for p in pts]
    pin.computeJointJacobians(cassie.model, plant.data, plant.q)
    pin.updateFramePlacements(cassie.model, plant.data)
    for fid in pin_frames:  # every contact point has stopped
        jac = pin.getFrameJacobian(cassie.model, plant.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        assert np.abs(jac @ plant.v).max() < 1e-6
    assert np.abs(cassie.loop_jacobian(plant.q) @ plant.v).max() < 1e-6  # (of 0.3 m/s)
    with pytest.raises(ValueError, match="vdot must be finite with shape"):
        plant.step(np.full(cassie.model.nv, np.nan))


def test_a_push_on_the_plant_keeps_its_contacts_and_loops(cassie):
    """The force's share of the accelerations moves the base its way and holds the feet and loops."""
    q = StandingController(cassie).equilibrium_configuration(cassie.q_stand)
    plant = ModelPlant(cassie, q, dt=DT, force=lambda t: np.array([50.0, 0.0, 0.0]))
    dv = plant.base_force_acceleration(np.array([50.0, 0.0, 0.0]))
    assert dv[0] > 0.1 and abs(dv[1]) < 0.1 * dv[0], dv[:6]  # the pelvis is pushed forward (m/s^2)
    pin.computeJointJacobians(cassie.model, plant.data, plant.q)
    pin.updateFramePlacements(cassie.model, plant.data)
    for points in cassie.feet.values():
        for p in points:
            jac = pin.getFrameJacobian(cassie.model, plant.data, plant._frames[p], pin.LOCAL_WORLD_ALIGNED)[:3]
            assert np.abs(jac @ dv).max() < 1e-6
    assert np.abs(cassie.loop_jacobian(plant.q) @ dv).max() < 1e-6
    plant.step(np.zeros(cassie.model.nv))  # the plant applies it itself
    assert plant.v == pytest.approx(DT * dv)


def test_standing_on_the_model_holds_and_dips_the_com(cassie):
    ctrl = StandingController(cassie)

    def dip(t):  # (dz, dvz, daz): 3 cm down over 0.5-1.0 s (a smooth cosine), then held
        s = np.clip((t - 0.5) / 0.5, 0.0, 1.0)
        w = np.pi / 0.5 if 0.0 < s < 1.0 else 0.0
        return (-0.015 * (1 - np.cos(np.pi * s)), -0.015 * w * np.sin(np.pi * s), -0.015 * w * w * np.cos(np.pi * s))

    q0 = ctrl.equilibrium_configuration(cassie.q_stand)
    ctrl.start(q0)  # (as examples/stand.py does: the pose it starts in is the one it holds)
    plant, outs = run_closed_loop(cassie, ctrl, dip, 2.0, q=q0, dt=DT)
    assert all(o.solved for o in outs)
    err = np.array([o.telemetry.com - o.telemetry.com_ref for o in outs])
    # still, dipping 3 cm in 0.5 s and held dipped: within 1 mm (0.06, 0.38, 0.38 mm when written)
    assert np.abs(err).max() < 1e-3, np.abs(err).max(axis=0)
    assert outs[-1].telemetry.com_ref[2] == pytest.approx(outs[0].telemetry.com_ref[2] - 0.03)
    assert plant.in_contact == {"left": True, "right": True} and plant.impacts == 0


@pytest.mark.parametrize("controller", ["hlip", "adaptive-state"])
def test_walking_on_the_model_the_low_level_is_clean(walks, cassie, controller):
    ctrl, plant, outs = walks[controller]
    assert all(o.solved for o in outs), sum(not o.solved for o in outs)
    assert len(ctrl.steps) >= 20 and plant.impacts == len(ctrl.steps)
    walking = [o.telemetry for o in outs if o.telemetry.phase == "walk"]
    height = np.array([tel.com[2] - tel.stance_sole[2] - tel.com_height_ref for tel in walking])
    assert np.sqrt(np.mean(height ** 2)) < 0.003 and np.abs(height).max() < 0.006, np.abs(height).max()
    landing = [np.linalg.norm(s.u_actual - s.u_cmd) for s in ctrl.steps[3:]]
    assert max(landing) < 0.01, landing
    tilt = max(spatial.base_tilt_deg(q) for q in plant.history[int(2.0 / DT):])  # the pelvis stays level
    assert tilt < 1.0, tilt
    assert np.abs(cassie.loop_residual(plant.q)).max() < 2e-3  # the loops drift less than 2 mm in 8 s


def test_adaptive_learns_what_hlip_misses_on_the_model(walks):
    """The only mismatch on the model is the planner's: H-LIP misses 0.5 m/s, adaptive-state
    learns the model's step-to-step map and tracks it."""
    v_hlip = com_velocity(walks["hlip"][2], 6.0)
    v_adaptive = com_velocity(walks["adaptive-state"][2], 6.0)
    assert abs(v_adaptive[0] - 0.5) < 0.03, v_adaptive
    assert abs(v_hlip[0] - 0.5) > 0.06, v_hlip  # what there is to learn (0.118 m/s when written)
    assert abs(v_adaptive[1]) < 0.03 and abs(v_hlip[1]) < 0.03
