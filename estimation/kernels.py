"""Compiled (numba) form of one control tick of :class:`estimation.inekf.ContactInEKF` and of
:class:`estimation.robot.RobotEstimator`'s output: the same maths as the filter's
``propagate``, ``set_contacts`` and ``correct`` (see their docstrings), written out for the
fixed sizes (15 + 3K) in one call instead of about a hundred small numpy calls.

Only the order of floating-point sums differs from the numpy methods (e.g. ``Phi`` is assembled
block by block instead of as ``I + A dt + (A dt)^2 / 2``), so results agree to rounding
(tests/test_estimation.py checks them against each other). The rotation maths is
:mod:`robots.spatial`'s own functions, compiled.

Compile cost: numba compiles these on first use (about 10 s on the 2-core machine of the
benchmarks) and caches the machine code beside this file (``__pycache__``); later processes load
it in well under a second. :data:`AVAILABLE` is False when numba is not installed (the extra
``stepwise[fast]``); the filter then runs its numpy methods.
"""

from __future__ import annotations

import numpy as np

from robots import spatial

try:
    import numba
except ImportError:  # pragma: no cover - exercised on an install without the extra
    numba = None

AVAILABLE = numba is not None

#: layout of the filter's parameter vector: gravity (3), then the squared densities / stds
PARAMS = ("gx", "gy", "gz", "gyro2", "accel2", "gyro_bias2", "accel_bias2", "contact2", "kinematics2")


def params(noise, gravity: np.ndarray) -> np.ndarray:
    """(9,) the parameter vector of :data:`PARAMS` from an :class:`InEKFNoise` and gravity (3,)."""
    return np.array([*np.asarray(gravity, dtype=float), noise.gyro ** 2, noise.accel ** 2,
                     noise.gyro_bias ** 2, noise.accel_bias ** 2, noise.contact ** 2, noise.kinematics ** 2])


if AVAILABLE:
    _so3_exp = numba.njit(spatial.so3_exp)
    _so3_jl = numba.njit(spatial.so3_left_jacobian)
    _quat_wxyz = numba.njit(spatial.matrix_to_quat_wxyz)

    @numba.njit(cache=True)
    def _propagate(P, R, cols, b, contact, gyro, accel, dt, prm):  # pragma: no cover (compiled)
        """ContactInEKF.propagate: P+ = Phi (P + Q_c dt) Phi^T, then the Euler mean."""
        n = P.shape[0]
        k = contact.shape[0]
        nx = 9 + 3 * k
        ib = nx
        ia = nx + 3
        nc = 2 + k
        h = 0.5 * dt * dt
        g0, g1, g2 = prm[0], prm[1], prm[2]
        # M = [R; [x_i]x R] (nx, 3), x_i = v, p, d_j  (= -A[:, b_g])
        M = np.empty((nx, 3))
        for r in range(3):
            for c in range(3):
                M[r, c] = R[r, c]
        for i in range(nc):
            x0, x1, x2 = cols[i, 0], cols[i, 1], cols[i, 2]
            s = 3 + 3 * i
            for c in range(3):
                r0, r1, r2 = R[0, c], R[1, c], R[2, c]
                M[s, c] = x1 * r2 - x2 * r1
                M[s + 1, c] = x2 * r0 - x0 * r2
                M[s + 2, c] = x0 * r1 - x1 * r0
        G = np.array([[0.0, -g2, g1], [g2, 0.0, -g0], [-g1, g0, 0.0]])  # [g]x
        # Phi = I + A dt + (A dt)^2 / 2 by blocks (A^2: [v,b_g] = -[g]x R, [p,phi] = [g]x,
        # [p,b_g] = -[v]x R, [p,b_a] = -R)
        Phi = np.eye(n)
        for a in range(3):
            for c in range(3):
                Phi[3 + a, c] = dt * G[a, c]
                Phi[6 + a, c] = h * G[a, c]
            Phi[6 + a, 3 + a] = dt
        for row in range(nx):
            for c in range(3):
                Phi[row, ib + c] = -dt * M[row, c]
        for a in range(3):
            for c in range(3):
                gr = G[a, 0] * R[0, c] + G[a, 1] * R[1, c] + G[a, 2] * R[2, c]
                Phi[3 + a, ib + c] -= h * gr
                Phi[6 + a, ib + c] -= h * M[3 + a, c]
                Phi[3 + a, ia + c] = -dt * R[a, c]
                Phi[6 + a, ia + c] = -h * R[a, c]
        # T = P + Q_c dt,  Q_c = s_g^2 M M^T (group block) + diag(s_a^2 I_v, s_d^2 I_d, s_bg^2, s_ba^2)
        T = P.copy()
        cg = prm[3] * dt
        for i in range(nx):
            for j in range(nx):
                T[i, j] += cg * (M[i, 0] * M[j, 0] + M[i, 1] * M[j, 1] + M[i, 2] * M[j, 2])
        for a in range(3):
            T[3 + a, 3 + a] += prm[4] * dt
            T[ib + a, ib + a] += prm[5] * dt
            T[ia + a, ia + a] += prm[6] * dt
        for j in range(k):
            if contact[j]:
                for a in range(3):
                    T[9 + 3 * j + a, 9 + 3 * j + a] += prm[7] * dt
        P[:, :] = np.dot(np.dot(Phi, T), Phi.T)
        # mean
        acc = np.empty(3)
        for a in range(3):
            acc[a] = (R[a, 0] * (accel[0] - b[3]) + R[a, 1] * (accel[1] - b[4]) + R[a, 2] * (accel[2] - b[5])
                      + prm[a])
        for a in range(3):
            cols[1, a] = cols[1, a] + cols[0, a] * dt + h * acc[a]
            cols[0, a] = cols[0, a] + acc[a] * dt
        w = np.empty(3)
        for a in range(3):
            w[a] = (gyro[a] - b[a]) * dt
        R[:, :] = np.dot(R, _so3_exp(w))

    @numba.njit(cache=True)
    def _set_contacts(P, R, cols, contact, new_contact, feet_body, prm):  # pragma: no cover (compiled)
        """ContactInEKF.set_contacts: touchdowns copy the position rows, lift-offs zero the slot."""
        k = contact.shape[0]
        for j in range(k):
            s = 9 + 3 * j
            if contact[j] and not new_contact[j]:
                P[s:s + 3, :] = 0.0
                P[:, s:s + 3] = 0.0
                cols[2 + j, :] = 0.0
            elif new_contact[j] and not contact[j]:
                for a in range(3):
                    cols[2 + j, a] = cols[1, a] + (R[a, 0] * feet_body[j, 0] + R[a, 1] * feet_body[j, 1]
                                                   + R[a, 2] * feet_body[j, 2])
                P[s:s + 3, :] = P[6:9, :]
                P[:, s:s + 3] = P[:, 6:9]
                for a in range(3):
                    P[s + a, s + a] += prm[8]
            contact[j] = new_contact[j]

    @numba.njit(cache=True)
    def _correct(P, R, cols, b, contact, feet_body, prm):  # pragma: no cover (compiled)
        """ContactInEKF.correct: S = H P H^T + N, K = P H^T S^-1, X+ = exp(-K z) X, P+ = (I - K H) P."""
        n = P.shape[0]
        k = contact.shape[0]
        nx = 9 + 3 * k
        m = 0
        for j in range(k):
            if contact[j]:
                m += 1
        if m == 0:
            return
        feet = np.empty(m, dtype=np.int64)
        r = 0
        for j in range(k):
            if contact[j]:
                feet[r] = j
                r += 1
        z = np.empty(3 * m)
        ph = np.empty((n, 3 * m))  # P H^T: columns p minus columns d_j
        for r in range(m):
            j = feet[r]
            s = 9 + 3 * j
            for a in range(3):
                z[3 * r + a] = ((R[a, 0] * feet_body[j, 0] + R[a, 1] * feet_body[j, 1] + R[a, 2] * feet_body[j, 2])
                                + cols[1, a] - cols[2 + j, a])
                for i in range(n):
                    ph[i, 3 * r + a] = P[i, 6 + a] - P[i, s + a]
        S = np.empty((3 * m, 3 * m))
        for r in range(m):
            s = 9 + 3 * feet[r]
            for a in range(3):
                for c in range(3 * m):
                    S[3 * r + a, c] = ph[6 + a, c] - ph[s + a, c]
                S[3 * r + a, 3 * r + a] += prm[8]
        gain = np.linalg.solve(S, np.ascontiguousarray(ph.T)).T  # (n, 3m)
        delta = np.dot(gain, z)
        # X <- exp(-delta_X) X, b <- b - delta_b
        phi = -delta[0:3]
        er = _so3_exp(phi)
        jl = _so3_jl(phi)
        rot = np.dot(er, R)
        R[:, :] = rot
        for i in range(2 + k):
            if i >= 2 and not contact[i - 2]:
                continue
            x = cols[i].copy()
            for a in range(3):
                e = -(jl[a, 0] * delta[3 + 3 * i] + jl[a, 1] * delta[4 + 3 * i] + jl[a, 2] * delta[5 + 3 * i])
                cols[i, a] = er[a, 0] * x[0] + er[a, 1] * x[1] + er[a, 2] * x[2] + e
        for a in range(6):
            b[a] -= delta[nx + a]
        P[:, :] = P - np.dot(gain, np.ascontiguousarray(ph.T))
        for i in range(n):
            for j in range(i + 1, n):
                sym = 0.5 * (P[i, j] + P[j, i])
                P[i, j] = sym
                P[j, i] = sym

    @numba.njit(cache=True)
    def filter_tick(P, R, cols, b, contact, new_contact, feet_body, gyro, accel, dt, prm):  # pragma: no cover
        """One tick: propagate over dt (skipped for dt <= 0), contacts, kinematic correction.
        Arrays are updated in place: P (n, n), R (3, 3), cols (2 + K, 3) ``[v, p, d_j]``,
        b (6,) ``[b_g, b_a]``, contact (K,) bool."""
        if dt > 0.0:
            _propagate(P, R, cols, b, contact, gyro, accel, dt, prm)
        _set_contacts(P, R, cols, contact, new_contact, feet_body, prm)
        _correct(P, R, cols, b, contact, feet_body, prm)

    @numba.njit(cache=True)
    def base_state(R, cols, b, r, gyro, joint_q, joint_v, q, v):  # pragma: no cover (compiled)
        """RobotEstimator.state into q (nq,), v (nv,): ``p_b = p - R r``, quaternion (x, y, z, w) of
        R, ``v_b = R^T v - w x r`` with ``w = gyro - b_g``, the joints as read."""
        for a in range(3):
            q[a] = cols[1, a] - (R[a, 0] * r[0] + R[a, 1] * r[1] + R[a, 2] * r[2])
        quat = _quat_wxyz(R)
        q[3], q[4], q[5], q[6] = quat[1], quat[2], quat[3], quat[0]
        q[7:] = joint_q
        w0, w1, w2 = gyro[0] - b[0], gyro[1] - b[1], gyro[2] - b[2]
        wr = (w1 * r[2] - w2 * r[1], w2 * r[0] - w0 * r[2], w0 * r[1] - w1 * r[0])
        for a in range(3):
            v[a] = (R[0, a] * cols[0, 0] + R[1, a] * cols[0, 1] + R[2, a] * cols[0, 2]) - wr[a]
        v[3], v[4], v[5] = w0, w1, w2
        v[6:] = joint_v
