"""PyBullet forward kinematics at a Pinocchio configuration, for the model agreement tests.

Independent of ``backends`` on purpose: the model tests check the generated URDF itself.
"""

import numpy as np
import pybullet as pb


def bullet_set(cid, body, robot, q):
    """Put the PyBullet robot at Pinocchio configuration q; returns link index by name."""
    links = {pb.getJointInfo(body, i, physicsClientId=cid)[12].decode(): i
             for i in range(pb.getNumJoints(body, physicsClientId=cid))}
    joints = {info[1].decode(): i for i in range(pb.getNumJoints(body, physicsClientId=cid))
              if (info := pb.getJointInfo(body, i, physicsClientId=cid))[2] != pb.JOINT_FIXED}
    ipos, iorn = pb.getDynamicsInfo(body, -1, physicsClientId=cid)[3:5]  # base frame = base inertial frame
    pos, orn = pb.multiplyTransforms(q[:3], q[3:7], ipos, iorn)
    pb.resetBasePositionAndOrientation(body, pos, orn, physicsClientId=cid)
    for name, i in joints.items():
        pb.resetJointState(body, i, q[robot.joint_q_index(name)], physicsClientId=cid)
    return links


def bullet_point(cid, body, links, link, point):
    """World position (3,) of ``point`` given in the URDF frame of ``link``."""
    st = pb.getLinkState(body, links[link], computeForwardKinematics=True, physicsClientId=cid)
    return np.asarray(pb.multiplyTransforms(st[4], st[5], point, [0, 0, 0, 1])[0])


def bullet_com(cid, body, links):
    """World centre of mass (3,) of the whole robot."""
    m0 = pb.getDynamicsInfo(body, -1, physicsClientId=cid)[0]
    acc = m0 * np.asarray(pb.getBasePositionAndOrientation(body, physicsClientId=cid)[0])
    total = m0
    for i in links.values():
        mi = pb.getDynamicsInfo(body, i, physicsClientId=cid)[0]
        acc += mi * np.asarray(pb.getLinkState(body, i, computeForwardKinematics=True, physicsClientId=cid)[0])
        total += mi
    return acc / total
