"""backends: MuJoCo and PyBullet agree on the same open-loop run (robot in the air, 0.1 s).

Measured with mujoco 4.0.1 / pybullet 3.2.7, sim_dt 0.5 ms (``pytest -s`` prints them):

* hanging robot (fixed base, feet off the floor), torques 5 % of the limits at 5 Hz (joints stay
  clear of their limits): joint trajectories agree within 1.2 mrad, for 0.1 rad of motion.
  It is MuJoCo's soft loop closure (solref 0.002 s, from the MJCF): sim_dt 0.1 ms alone
  changes nothing (1.18 mrad), solref 0.001 s gives 0.69 mrad, solref 0.0005 s at 0.1 ms 0.17.
* the same run with PyBullet's armature left out (``armature="none"``): 35 mrad, so the
  rotors standing in for MuJoCo's armature are what makes the engines agree; MuJoCo
  with armature zeroed vs PyBullet without rotors agree to 1.2 mrad. The default rotors (a
  fixed rotor bank) and the rotor pairs on the robot (``armature="pairs"``) agree to 0.23 mrad; floating in the air, the bank is 1.09 mrad (joints)
  and 0.14e-3 (quaternion) off MuJoCo, the pairs 1.08 mrad and 0.08e-3.
* start with the springs deflected (random loop-closed configuration), zero torque: the heel
  springs ring against the achilles loop, and MuJoCo's soft loop (solref 0.002 s) lets them
  ring differently: up to 20 mrad on the spring joints, 15 mrad on the others (MuJoCo solref
  0.001 s: 10 mrad; 0.0005 s at sim_dt 0.1 ms: 3 mrad).
* floating robot (gravity on, in the air, initial base twist, 5 % torques): base position
  within 0.013 mm, orientation 0.19 mrad, joints 1.1 mrad.

Tolerances are about twice the measured figures.
"""

import numpy as np
import pytest

import backends
from backends.base import quat_to_matrix

T = 0.1


def torques(robot, t, amp):
    return amp * robot.torque_limit * np.sin(2 * np.pi * 5.0 * t + np.arange(robot.nu))


def run(sim, robot, q, v=None, amp=0.05):
    """(steps, nq) configurations over T s of the open-loop torque sequence."""
    sim.reset(q, v)
    out = []
    for _ in range(int(round(T / sim.control_dt))):
        sim.step(torques(robot, sim.time, amp))
        out.append(sim.state().q)
    return np.array(out)


@pytest.fixture(scope="module")
def hanging_q(cassie):
    q = cassie.q_stand.copy()
    q[2] += 0.3
    return q


@pytest.fixture(scope="module")
def hanging(cassie):
    sims = {"mujoco": backends.make("mujoco", cassie, fixed_base=True),
            "pybullet": backends.make("pybullet", cassie, fixed_base=True),
            "pybullet-none": backends.make("pybullet", cassie, fixed_base=True, armature="none")}
    yield sims
    for s in sims.values():
        s.close()


def joint_error(a, b):
    """Max abs difference of the joint coordinates (steps, nq) -> (n_joints,)."""
    return np.abs(a[:, 7:] - b[:, 7:]).max(axis=0)


def worst(robot, err):
    i = int(np.argmax(err))
    return f"{err[i] * 1e3:.2f} mrad ({robot.description.joints[i].name})"


def test_hanging_robot_same_torques_same_joint_trajectories(cassie, hanging, hanging_q):
    mj = run(hanging["mujoco"], cassie, hanging_q)
    pb = run(hanging["pybullet"], cassie, hanging_q)
    lo, hi = cassie.model.lowerPositionLimit[7:], cassie.model.upperPositionLimit[7:]
    assert np.all(mj[:, 7:] > lo + 0.01) and np.all(mj[:, 7:] < hi - 0.01), "run must stay clear of joint limits"
    assert np.all(mj[0, :7] == hanging_q[:7]) and np.abs(pb[:, :7] - hanging_q[:7]).max() <= 1e-12
    err = joint_error(mj, pb)
    motion = np.abs(mj[:, 7:] - hanging_q[7:]).max()
    print(f"hanging, 5% torques: MuJoCo vs PyBullet {worst(cassie, err)} over {motion * 1e3:.0f} mrad of motion")
    assert motion >= 0.05
    assert err.max() <= 3e-3
    # the loops stay closed in both
    for traj in (mj, pb):
        assert max(np.abs(cassie.loop_residual(q)).max() for q in traj[::10]) <= 1e-3


def test_armature_matters_and_rotors_reproduce_it(cassie, hanging, hanging_q):
    """PyBullet has no armature: leaving it out costs 35 mrad; MuJoCo without armature agrees again."""
    mj_model = hanging["mujoco"].model
    arm = mj_model.dof_armature.copy()
    mj = run(hanging["mujoco"], cassie, hanging_q)
    rotors = joint_error(mj, run(hanging["pybullet"], cassie, hanging_q))
    none = joint_error(mj, run(hanging["pybullet-none"], cassie, hanging_q))
    try:
        mj_model.dof_armature[:] = 0.0
        both_none = joint_error(run(hanging["mujoco"], cassie, hanging_q),
                                run(hanging["pybullet-none"], cassie, hanging_q))
    finally:
        mj_model.dof_armature[:] = arm
    print(f"armature: PyBullet rotors {worst(cassie, rotors)}, PyBullet without armature {worst(cassie, none)}, "
          f"both without armature {worst(cassie, both_none)}")
    assert none.max() >= 10 * rotors.max()
    assert both_none.max() <= 3e-3


def test_rotor_bank_is_the_rotor_pairs_without_their_links(cassie, hanging, hanging_q):
    """The default rotors sit on a fixed rotor bank (one disc a motor, geared across the two bodies):
    the robot keeps its own links, and the joints move as with the rotor pairs on the robot."""
    import pybullet as pb

    bank, none = hanging["pybullet"], hanging["pybullet-none"]
    assert bank.armature == "rotors" and bank.bank is not None
    n_robot = pb.getNumJoints(none.body, physicsClientId=none.client)
    assert pb.getNumJoints(bank.body, physicsClientId=bank.client) == n_robot
    assert pb.getNumJoints(bank.bank, physicsClientId=bank.client) == len(bank.rotors) == cassie.nu
    assert len(bank.gear_constraints) == cassie.nu
    assert not pb.getCollisionShapeData(bank.bank, -1, physicsClientId=bank.client)
    with backends.make("pybullet", cassie, fixed_base=True, armature="pairs") as pairs:
        assert pb.getNumJoints(pairs.body, physicsClientId=pairs.client) == n_robot + 2 * cassie.nu
        err = joint_error(run(pairs, cassie, hanging_q), run(bank, cassie, hanging_q))
    print(f"rotor bank vs rotor pairs, hanging: {worst(cassie, err)}")
    assert err.max() <= 5e-4


def test_deflected_springs_ring_alike(cassie, hanging):
    rng = np.random.default_rng(3)
    spring = [cassie.joint_q_index(j) - 7 for j in cassie.spring_joints]
    other = [i for i in range(cassie.model.nq - 7) if i not in spring]
    worst_spring = worst_other = 0.0
    for _ in range(2):
        q = cassie.random_configuration(rng)
        q[:7] = cassie.q_stand[:7]
        q[2] += 0.3
        err = joint_error(run(hanging["mujoco"], cassie, q, amp=0.0), run(hanging["pybullet"], cassie, q, amp=0.0))
        worst_spring = max(worst_spring, err[spring].max())
        worst_other = max(worst_other, err[other].max())
    print(f"deflected springs, zero torque: spring joints {worst_spring * 1e3:.1f} mrad, others {worst_other * 1e3:.1f} mrad")
    assert worst_spring <= 0.04
    assert worst_other <= 0.03


def test_floating_robot_in_the_air_agrees(cassie):
    q = cassie.q_stand.copy()
    q[2] += 0.3
    v = np.zeros(cassie.model.nv)
    v[:6] = [0.3, -0.2, 0.1, 0.4, -0.3, 0.2]
    trajs = {}
    for name in ("mujoco", "pybullet"):
        with backends.make(name, cassie) as sim:
            trajs[name] = run(sim, cassie, q, v)
            assert not sim.floor_contacts()
    a, b = trajs["mujoco"], trajs["pybullet"]
    pos = np.abs(a[:, :3] - b[:, :3]).max()
    rot = max(np.linalg.norm(quat_to_matrix(x[3:7]) - quat_to_matrix(y[3:7]), 2) for x, y in zip(a, b))
    err = joint_error(a, b)
    print(f"floating, in the air: base position {pos * 1e3:.3f} mm, orientation {rot * 1e3:.2f} mrad, "
          f"joints {worst(cassie, err)}; fell {(q[2] - a[-1, 2]) * 1e3:.0f} mm")
    assert pos <= 5e-5
    assert rot <= 1e-3
    assert err.max() <= 3e-3
