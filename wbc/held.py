"""Joints held by a stiff joint PD outside the QP (e.g. a humanoid's waist and arms).

Some robots walk best with the QP on the legs alone: the upper body is servoed to a fixed
pose by a joint PD law whose torques the QP does not choose. :class:`HeldJoints` is that PD
law, and says how the QP sees it (see the class docstring). Which joints are held and with
which gains is the robot's gait description (``WbcConfig.held_joints``: joint globs ->
``(kp, kd)``); nothing here knows a robot.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Mapping, Sequence

import numpy as np


class HeldJoints:
    """A joint PD on some motors, outside the QP.

    For the held motors ``h`` (k of the nu motors, joint-space indices ``iq``, ``iv``):

    .. math::

        \\tau_h = \\mathrm{sat}_{\\pm\\tau_{max,h}}\\big(K_p (q_{ref} - q_h) - K_d \\dot q_h\\big)

    from the measured state of the tick. The QP is told these torques as known generalised
    torques and has no choice over them:

    .. math::

        M \\dot v + h + D v = S_a^T \\tau_{QP} + S_h^T \\tau_h + J_h^T \\lambda + J_c^T f,
        \\qquad \\tau_{QP, h} = 0

    (``S_h^T tau_h`` enters through the QP's ``passive_torque``; the held motors are
    zero-torque motors of the QP, their limits ``l = u = 0``). The command sent to the motors is
    ``tau = tau_QP + S_h^T tau_h``: exactly the torques the QP's dynamics assumed, so the
    accelerations it plans (the held joints' included) are the model's response to what is
    sent. The held joints' accelerations are free variables of the QP fixed by the dynamics,
    not by a task: the QP plans the legs knowing the reaction of the held bodies, but cannot
    use them (e.g. swing a heavy torso as a reaction wheel). The posture task's rows on held
    joints get weight 0 (:class:`wbc.controller.WholeBodyController`). This is
    ``WbcConfig.held_mode = "torque"``.

    ``held_mode = "acceleration"`` instead prescribes the held joints' accelerations in the QP
    (:class:`wbc.constraints.JointServo`, gains ``held_acceleration = (k_p, k_d)`` in 1/s^2, 1/s):

    .. math::

        \\dot v_h = -k_p (q_h - q_{ref}) - k_d \\dot q_h, \\qquad
        M \\dot v + h + D v = S_a^T \\tau_{QP} + S_h^T \\lambda_h + J_c^T f, \\qquad \\tau_{QP, h} = 0

    with ``lambda_h`` free: the QP plans the legs as if the held bodies moved so (rigidly, with
    ``k_p = k_d = 0``), whatever torque that takes; the motors still get ``tau_h`` above, not
    ``lambda_h``. The QP's model and the plant then differ by ``S_h^T (tau_h - lambda_h)``.

    Measured on the G1 (issue 37, MuJoCo, seed 1): both modes fell (10.0 s, 13.9 s of the
    forward profile) where the whole body in the QP walks it; see :data:`robots.g1.HELD_JOINTS`.

    Args:
        names: (nu,) actuated joint names, in motor order.
        iq, iv: (nu,) their configuration and velocity indices.
        torque_limit: (nu,) motor torque limits, N m.
        gains: joint glob -> ``(kp, kd)`` (N m/rad, N m s/rad); the first glob that matches a
            motor's joint gives its gains, motors no glob matches are left to the QP.

    Raises:
        ValueError: a glob that matches no actuated joint, or a gain that is not a finite
            number >= 0 (the message names it).
    """

    def __init__(self, names: Sequence[str], iq: Sequence[int], iv: Sequence[int], torque_limit: np.ndarray,
                 gains: Mapping[str, tuple[float, float]]) -> None:
        names = list(names)
        for pat, value in gains.items():
            check_gains(pat, value)
            if not any(fnmatch.fnmatchcase(n, pat) for n in names):
                raise ValueError(f"held_joints.{pat}: matches no actuated joint")
        motors, kp, kd = [], [], []
        for k, name in enumerate(names):
            for pat, (p, d) in gains.items():
                if fnmatch.fnmatchcase(name, pat):
                    motors.append(k)
                    kp.append(float(p))
                    kd.append(float(d))
                    break
        self.nu = len(names)
        #: (k,) motor indices of the held joints
        self.motors = np.array(motors, dtype=int)
        #: (nu,) bool: held motors
        self.mask = np.zeros(self.nu, dtype=bool)
        self.mask[self.motors] = True
        self.names = [names[k] for k in motors]
        self.iq = np.asarray(iq, dtype=int)[self.motors]
        self.iv = np.asarray(iv, dtype=int)[self.motors]
        self.kp, self.kd = np.array(kp), np.array(kd)
        self.limit = np.asarray(torque_limit, float)[self.motors]
        #: (k,) reference angles, rad (set by :meth:`set_reference`)
        self.q_ref = np.zeros(len(motors))

    def __len__(self) -> int:
        return len(self.motors)

    def set_reference(self, q: np.ndarray) -> None:
        """Hold the held joints at their angles in ``q`` (nq,)."""
        self.q_ref[:] = q[self.iq]

    def torque(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(k,) the PD torques at the state ``q`` (nq,), ``v`` (nv,), within the motor limits."""
        tau = self.kp * (self.q_ref - q[self.iq]) - self.kd * v[self.iv]
        return np.clip(tau, -self.limit, self.limit)

    def generalized(self, tau_h: np.ndarray, nv: int) -> np.ndarray:
        """(nv,) ``S_h^T tau_h``: the held torques as generalised torques."""
        out = np.zeros(nv)
        out[self.iv] = tau_h
        return out

    def motor_torques(self, tau_h: np.ndarray) -> np.ndarray:
        """(nu,) the held torques in the motor vector (0 on the QP's motors)."""
        out = np.zeros(self.nu)
        out[self.motors] = tau_h
        return out


def check_gains(where: str, value) -> tuple[float, float]:
    """``(kp, kd)`` of a held joint glob, checked: two finite numbers >= 0 (ValueError names ``where``)."""
    ok = isinstance(value, (tuple, list)) and len(value) == 2 and all(
        isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool) and np.isfinite(x) and x >= 0
        for x in value)
    if not ok:
        raise ValueError(f"held_joints.{where}: expected (kp, kd), two finite numbers >= 0, got {value!r}")
    return float(value[0]), float(value[1])

