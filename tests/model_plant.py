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
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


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
                 touchdown: float = 300.0) -> None:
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

    def heights(self) -> dict[str, float]:
        """Foot name -> height of its lowest contact point above the ground, m."""
        pin.framesForwardKinematics(self.model, self.data, self.q)
        return {f: min(float(self.data.oMf[self._frames[p]].translation[2]) for p in points)
                for f, points in self.feet.items()}

    def foot_force(self) -> dict[str, float]:
        """Foot name -> the normal force it reports (``touchdown`` in contact, else 0), N."""
        return {f: (self.touchdown if c else 0.0) for f, c in self.in_contact.items()}

    def _impact(self, feet: list[str]) -> None:
        m, d, q = self.model, self.data, self.q
        pin.computeJointJacobians(m, d, q)
        pin.updateFramePlacements(m, d)
        rows = [self.robot.loop_jacobian(q)]
        rows += [pin.getFrameJacobian(m, d, self._frames[p], pin.LOCAL_WORLD_ALIGNED)[:3]
                 for f in feet for p in self.feet[f]]
        jac = np.vstack(rows)
        mass = pin.crba(m, d, q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        minv_jt = np.linalg.solve(mass, jac.T)
        impulse = np.linalg.lstsq(jac @ minv_jt, jac @ self.v, rcond=1e-9)[0]
        self.v = self.v - minv_jt @ impulse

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
        self.v = self.v + self.dt * vdot
        self.q = pin.integrate(self.model, self.q, self.dt * self.v)
        self.t += self.dt
        self.history.append(self.q.copy())
        for f, h in self.heights().items():
            if self.in_contact[f] and h > self.LIFT:
                self.in_contact[f] = False
        self.land()


def run_closed_loop(robot, controller, command, duration: float, q: np.ndarray | None = None,
                    dt: float = 0.001) -> tuple[ModelPlant, list]:
    """``controller`` on :class:`ModelPlant` for ``duration`` s; ``command(t)`` gives each
    tick's command. Returns the plant and every tick's controller output."""
    q0 = controller.equilibrium_configuration(robot.q_stand) if q is None else q
    plant = ModelPlant(robot, q0, dt=dt)
    outputs = []
    for _ in range(int(round(duration / dt))):
        out = controller.update(plant.t, plant.q, plant.v, plant.foot_force(), command(plant.t))
        outputs.append(out)
        plant.step(out.qp.vdot)
    return plant, outputs
