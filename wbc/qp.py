"""The task-space-control QP (TSC-QP) on a Pinocchio model, solved by ProxQP.

Decision variables ``x = [vdot (nv), tau (nu), lambda (n_h), f (n_c)]``: generalised
accelerations, motor torques, holonomic-constraint forces (loop closures, locked
springs) and contact forces. At each tick it solves

.. math::

    \\min_x \\; \\sum_i \\| J_i \\dot v + \\dot J_i v - a^*_i \\|^2_{W_i}
        + w_\\tau \\|\\tau\\|^2 + w_{\\Delta\\tau} \\|\\tau - \\tau_{prev}\\|^2
        + w_f \\|f\\|^2 + w_{\\dot v} \\|\\dot v\\|^2 + w_\\lambda \\|\\lambda\\|^2

    \\text{s.t.}\\quad M \\dot v + h = S^T \\tau + J_h^T \\lambda + J_c^T f - D v
        \\qquad \\text{(floating-base dynamics, joint damping D)}

    J_h \\dot v + \\dot J_h v = -K_p c(q) - K_d J_h v
        \\qquad \\text{(loops and locked joints, drift-stabilised)}

    J_{c,k} \\dot v + \\dot J_{c,k} v = -K_d J_{c,k} v \\;\\; (k \\text{ in stance}),
        \\qquad f_k = 0 \\;\\; (k \\text{ in swing})

    F_k f_k \\le 0, \\quad f_{min} \\le f_{k,n} \\le f_{max}
        \\qquad \\text{(friction pyramid, unilateral normal force)}

    -\\tau_{max} \\le \\tau \\le \\tau_{max}, \\quad \\tau_j = 0 \\;\\; (j \\text{ in zero-torque set})

The task accelerations are ``a*_i = a_ref - Kp e - Kd (J v - v_ref)`` (see
:mod:`wbc.tasks`). Equality rows whose Jacobian vanishes are never built (planar loops
expose only their constrained directions, see :class:`~wbc.constraints.LoopClosure`).
On a solver failure the previous torques, damped, are returned; the failure is counted
and logged, and the torques are never NaN.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .constraints import HolonomicConstraint
from .contacts import Contact
from .kinematics import KinematicsCache
from .solvers import ProxQPSolver, QPSolver
from .tasks import Task

log = logging.getLogger(__name__)
BIG = 1e9


@dataclass
class QPWeights:
    """Regularisation weights of the QP cost (task weights live in the tasks)."""

    torque: float = 1e-4
    torque_rate: float = 1e-3
    force: float = 1e-6
    vdot: float = 1e-6
    constraint_force: float = 1e-8


@dataclass
class QPResult:
    """One solve: torques (nu,), accelerations (nv,), contact forces per contact, status."""

    tau: np.ndarray
    vdot: np.ndarray
    contact_forces: dict[str, np.ndarray]
    solved: bool
    status: str
    timings: dict[str, float] = field(default_factory=dict)
    constraint_forces: dict[str, np.ndarray] = field(default_factory=dict)


class TaskSpaceQP:
    """Task-space QP for a floating-base Pinocchio model (see the module docstring).

    Args:
        nv: model velocity dimension.
        actuated_v: (nu,) v indices of the motors (``S = I[actuated_v]``).
        torque_limit: (nu,) joint-side torque limits.
        tasks, contacts, constraints: the QP's pieces.
        damping: (nv,) viscous joint damping of the model (``-D v`` joins the dynamics).
        weights: regularisation weights.
        solver: a :class:`~wbc.solvers.QPSolver` (default ProxQP dense).
    """

    def __init__(self, nv: int, actuated_v: Sequence[int], torque_limit: np.ndarray, tasks: Sequence[Task],
                 contacts: Sequence[Contact], constraints: Sequence[HolonomicConstraint],
                 damping: np.ndarray | None = None, weights: QPWeights | None = None,
                 solver: QPSolver | None = None, fallback_decay: float = 0.95) -> None:
        self.nv = nv
        self.actuated_v = np.asarray(actuated_v, dtype=int)
        self.nu = len(self.actuated_v)
        self.torque_limit = np.asarray(torque_limit, float)
        if self.torque_limit.shape != (self.nu,) or np.any(self.torque_limit <= 0):
            raise ValueError(f"torque_limit must be ({self.nu},) positive, got {self.torque_limit}")
        self.tasks = list(tasks)
        self.contacts = list(contacts)
        self.constraints = list(constraints)
        self.damping = np.zeros(nv) if damping is None else np.asarray(damping, float)
        self.weights = weights or QPWeights()
        self.solver = solver or ProxQPSolver()
        self.fallback_decay = fallback_decay
        self.zero_torque = np.zeros(self.nu, dtype=bool)
        self.tau_prev = np.zeros(self.nu)
        self.solves = 0
        self.failures = 0
        self._layout()

    # ------------------------------------------------------------------ layout
    def _layout(self) -> None:
        self.n_h = sum(c.dim for c in self.constraints)
        self.n_c = sum(c.dim for c in self.contacts)
        self.n = self.nv + self.nu + self.n_h + self.n_c
        self.n_eq = self.nv + self.n_h + self.n_c
        self.n_in = sum(c.n_friction for c in self.contacts)
        self.i_tau = slice(self.nv, self.nv + self.nu)
        self.i_lam = slice(self.i_tau.stop, self.i_tau.stop + self.n_h)
        self.i_f = slice(self.i_lam.stop, self.n)
        self.H = np.zeros((self.n, self.n))
        self.g = np.zeros(self.n)
        self.A = np.zeros((self.n_eq, self.n))
        self.b = np.zeros(self.n_eq)
        self.C = np.zeros((self.n_in, self.n))
        self.l = np.full(self.n_in, -BIG)
        self.u = np.zeros(self.n_in)
        self.l_box = np.full(self.n, -BIG)
        self.u_box = np.full(self.n, BIG)
        # static blocks: -S^T in the dynamics, friction pyramids
        self.A[self.actuated_v, self.nv + np.arange(self.nu)] = -1.0
        row, col = 0, self.i_f.start
        for c in self.contacts:
            self.C[row:row + c.n_friction, col:col + c.dim] = c.friction_matrix()
            row += c.n_friction
            col += c.dim

    def set_zero_torque(self, mask: np.ndarray) -> None:
        """(nu,) bool: motors forced to zero torque (e.g. the stance toe of Cassie)."""
        self.zero_torque[:] = mask

    def contact(self, name: str) -> Contact:
        for c in self.contacts:
            if c.name == name:
                return c
        raise KeyError(f"no contact named {name!r}; contacts: {[c.name for c in self.contacts]}")

    def task(self, name: str) -> Task:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(f"no task named {name!r}; tasks: {[t.name for t in self.tasks]}")

    # ------------------------------------------------------------------ solve
    def solve(self, cache: KinematicsCache, passive_torque: np.ndarray | None = None) -> QPResult:
        """Assemble and solve at the cache's state; returns torques that are always finite.

        Args:
            cache: the tick's Pinocchio terms.
            passive_torque: (nv,) known generalised torques (e.g. compliant springs ``-K q``).
        """
        t0 = time.perf_counter()
        nv, w = self.nv, self.weights
        H, g, A, b = self.H, self.g, self.A, self.b
        H[:] = 0.0
        g[:] = 0.0
        # --- cost: tasks on vdot
        Hvv = H[:nv, :nv]
        for t in self.tasks:
            if not t.active:
                continue
            J = t.compute_jacobian(cache)
            r = t.compute_drift(cache) - t.desired_acceleration(cache, J)
            WJ = t.weight[:, None] * J
            Hvv += J.T @ WJ
            g[:nv] += WJ.T @ r
        Hvv[np.diag_indices(nv)] += w.vdot
        it = np.arange(self.i_tau.start, self.i_tau.stop)
        H[it, it] = w.torque + w.torque_rate
        g[self.i_tau] = -w.torque_rate * self.tau_prev
        il = np.arange(self.i_lam.start, self.i_lam.stop)
        H[il, il] = w.constraint_force
        jf = np.arange(self.i_f.start, self.i_f.stop)
        H[jf, jf] = w.force
        # --- dynamics: M vdot - S^T tau - J_h^T lam - J_c^T f = -h - D v
        A[:nv, :nv] = cache.M
        b[:nv] = -cache.h - self.damping * cache.v
        if passive_torque is not None:
            b[:nv] += passive_torque
        row, col = nv, self.i_lam.start
        for c in self.constraints:
            J = c.compute_jacobian(cache)
            A[:nv, col:col + c.dim] = -J.T
            A[row:row + c.dim, :nv] = J
            b[row:row + c.dim] = c.desired_acceleration(cache, J) - c.compute_drift(cache)
            row += c.dim
            col += c.dim
        for c in self.contacts:
            c.update(cache)
            A[:nv, col:col + c.dim] = -c.J.T
            A[row:row + c.dim, col:col + c.dim] = 0.0
            if c.active:
                A[row:row + c.dim, :nv] = c.J
                b[row:row + c.dim] = -c.kd * (c.J @ cache.v) - c.drift
                n_idx = col + c.normal_rows()
                self.l_box[col:col + c.dim] = -BIG
                self.u_box[col:col + c.dim] = BIG
                self.l_box[n_idx] = c.f_min
                self.u_box[n_idx] = c.f_max
            else:
                A[row:row + c.dim, :nv] = 0.0
                A[row:row + c.dim, col:col + c.dim] = np.eye(c.dim)
                b[row:row + c.dim] = 0.0
                self.l_box[col:col + c.dim] = -BIG
                self.u_box[col:col + c.dim] = BIG
            row += c.dim
            col += c.dim
        lim = np.where(self.zero_torque, 0.0, self.torque_limit)
        self.l_box[self.i_tau] = -lim
        self.u_box[self.i_tau] = lim
        t1 = time.perf_counter()
        x, ok = self.solver.solve(H, g, A, b, self.C, self.l, self.u, self.l_box, self.u_box)
        t2 = time.perf_counter()
        self.solves += 1
        if ok:
            tau = np.clip(x[self.i_tau], -lim, lim)
            vdot = x[:nv].copy()
            f = x[self.i_f]
        else:
            self.failures += 1
            log.warning("QP failed (%s) at solve %d; damped previous torques used (%d failures)",
                        self.solver.status, self.solves, self.failures)
            tau = self.fallback_decay * self.tau_prev
            vdot = np.zeros(nv)
            f = np.zeros(self.n_c)
        self.tau_prev = tau.copy()
        forces, col = {}, 0
        for c in self.contacts:
            forces[c.name] = np.array(c.point_forces(f[col:col + c.dim]))
            col += c.dim
        lam, col = {}, self.i_lam.start
        for c in self.constraints:
            lam[c.name] = x[col:col + c.dim].copy() if ok else np.zeros(c.dim)
            col += c.dim
        return QPResult(tau, vdot, forces, ok, self.solver.status,
                        {"assemble": t1 - t0, "solve": t2 - t1}, lam)
