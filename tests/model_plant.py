"""The controller's own model as the plant: an engine-free closed loop (tests only).

As TSID's formulation tests do, the state is integrated from the QP's own accelerations
``vdot`` (semi-implicit Euler, ``v += dt vdot``, ``q = integrate(q, dt v)``): the plant is the
QP's dynamics, loops and contacts exactly, so a run on it checks the whole-body controller's
and the planners' logic with no simulator's contact model, friction, springs or actuators in
between. The ground is the plane z = 0. A foot that is not in contact and whose lowest contact
point reaches the ground lands: a plastic impact (every contact point of the feet in contact
and every loop closure stops, ``v+ = v - M^-1 J^T (J M^-1 J^T)^-1 J v``) and from then on it
reports ``touchdown`` newtons until it lifts 2 mm off the ground. What the QP holds in contact
stays there (its contact accelerations are zero), so the plant never pushes back: a stance foot
is a foot the controller says is one.

``force`` (t -> (3,) N, world frame) pushes the base at its centre of mass, as the backends'
drags do; the controller does not know it. Its share of the accelerations is the constrained
response ``P M^-1 J_p^T F`` with ``P = I - M^-1 J_c^T (J_c M^-1 J_c^T)^-1 J_c`` (``J_c``: the loop
closures and the contact points of the feet in contact), so the contacts and loops still hold.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from robots.spatial import skew


class ModelPlant:
    """Integrate ``robot``'s Pinocchio model from the controller's accelerations.

    Args:
        robot: a :class:`robots.RobotModel` (the controller's own).
        q: (nq,) initial configuration, feet on z = 0; v: (nv,) initial velocity (default 0).
        dt: control period, s.
        touchdown: normal force a foot in contact reports, N (above the gait's touchdown force).
    """

    LIFT = 0.002  # m: a foot in contact whose lowest point rises this far has left the ground

    def __init__(self, robot, q: np.ndarray, v: np.ndarray | None = None, dt: float = 0.001,
                 touchdown: float = 300.0, force=None) -> None:
        self.robot, self.model = robot, robot.model
        self.data = self.model.createData()
        self.q = np.array(q, dtype=float)
        self.v = np.zeros(self.model.nv) if v is None else np.array(v, dtype=float)
        self.dt, self.touchdown, self.t = dt, touchdown, 0.0
        self.feet = robot.feet
        self._frames = {p: self.model.getFrameId(p) for points in self.feet.values() for p in points}
        low = self.heights()
        self.in_contact = {f: bool(h <= self.LIFT) for f, h in low.items()}
        self.impacts = 0
        self.history: list[np.ndarray] = []  # q (nq,) after each step
        self.force = force
        self._base = self.model.getJointId(self.model.names[1])

    def heights(self) -> dict[str, float]:
        """Foot name -> height of its lowest contact point above the ground, m."""
        pin.framesForwardKinematics(self.model, self.data, self.q)
        return {f: min(float(self.data.oMf[self._frames[p]].translation[2]) for p in points)
                for f, points in self.feet.items()}

    def foot_force(self) -> dict[str, float]:
        """Foot name -> the normal force it reports (``touchdown`` in contact, else 0), N."""
        return {f: (self.touchdown if c else 0.0) for f, c in self.in_contact.items()}

    def _constrained(self, feet: list[str], generalized: np.ndarray) -> np.ndarray:
        """``P M^-1 generalized`` (nv,): what a generalized force or impulse does with the loops
        and the contact points of ``feet`` held (see the module docstring)."""
        m, d, q = self.model, self.data, self.q
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        rows = [self.robot.loop_jacobian(q)]
        rows += [pin.getFrameJacobian(m, d, self._frames[p], pin.LOCAL_WORLD_ALIGNED)[:3]
                 for f in feet for p in self.feet[f]]
        jac = np.vstack(rows)
        mass = pin.crba(m, d, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        free = np.linalg.solve(mass, generalized)
        minv_jt = np.linalg.solve(mass, jac.T)
        return free - minv_jt @ np.linalg.lstsq(jac @ minv_jt, jac @ free, rcond=1e-9)[0]

    def base_force_acceleration(self, force: np.ndarray) -> np.ndarray:
        """(nv,) the accelerations a world force (3,) N at the base's centre of mass adds."""
        m, d = self.model, self.data
        pin.computeJointJacobians(m, d, self.q)
        jac = pin.getJointJacobian(m, d, self._base, pin.LOCAL_WORLD_ALIGNED)
        lever = d.oMi[self._base].rotation @ m.inertias[self._base].lever
        point = jac[:3] - skew(lever) @ jac[3:]
        return self._constrained([f for f, c in self.in_contact.items() if c], point.T @ np.asarray(force, float))

    def _impact(self, feet: list[str]) -> None:
        mass = pin.crba(self.model, self.data, self.q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        self.v = self._constrained(feet, mass @ self.v)  # the velocity with the contacts stopped

    def land(self) -> None:
        """Feet that reached the ground since the last tick land (a plastic impact)."""
        low = self.heights()
        landed = [f for f, h in low.items() if h <= 0.0 and not self.in_contact[f]]
        if landed:
            for f in landed:
                self.in_contact[f] = True
            self._impact([f for f, c in self.in_contact.items() if c])
            self.impacts += len(landed)

    def step(self, vdot: np.ndarray) -> None:
        """Advance one control period with the accelerations ``vdot`` (nv,)."""
        vdot = np.asarray(vdot, dtype=float)
        if vdot.shape != self.v.shape or not np.all(np.isfinite(vdot)):
            raise ValueError(f"vdot must be finite with shape {self.v.shape}, got {vdot.shape}")
        if self.force is not None:
            vdot = vdot + self.base_force_acceleration(self.force(self.t))
        self.v = self.v + self.dt * vdot
        self.q = pin.integrate(self.model, self.q, self.dt * self.v)
        self.t += self.dt
        self.history.append(self.q.copy())
        for f, h in self.heights().items():
            if self.in_contact[f] and h > self.LIFT:
                self.in_contact[f] = False
        self.land()


def run_closed_loop(robot, controller, command, duration: float, q: np.ndarray | None = None,
                    dt: float = 0.001, force=None) -> tuple[ModelPlant, list]:
    """``controller`` on :class:`ModelPlant` for ``duration`` s; ``command(t)`` gives each
    tick's command, ``force(t)`` (3,) N the push on the base it does not know (None: none).
    Returns the plant and every tick's controller output."""
    q0 = controller.equilibrium_configuration(robot.q_stand) if q is None else q
    plant = ModelPlant(robot, q0, dt=dt, force=force)
    outputs = []
    for _ in range(int(round(duration / dt))):
        out = controller.update(plant.t, plant.q, plant.v, plant.foot_force(), command(plant.t))
        outputs.append(out)
        plant.step(out.qp.vdot)
    return plant, outputs
