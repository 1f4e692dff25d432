"""Right-invariant, contact-aided extended Kalman filter on SE_{2+K}(3) with IMU biases, after
Hartley, Ghaffari, Eustice & Grizzle (RSS 2018; IJRR 2020). Our own code and notation; numpy.

State: the IMU frame's orientation ``R`` (world from IMU), velocity ``v`` and position ``p`` of
the IMU origin in the world, the world position ``d_j`` of every foot ``j`` in contact (one slot
per foot, used while the foot is in contact), and the gyro and accelerometer biases ``b_g``,
``b_a`` (3,) in the IMU frame. ``X = (R, [v, p, d_1 .. d_K])`` is an element of SE_{2+K}(3)
(:mod:`estimation.lie`); the biases live beside it in R^6.

Error: right-invariant on the group, additive on the biases::

    eta = X_hat X^-1 = exp(xi),  xi = [phi, xi_v, xi_p, xi_d1 .. xi_dK]   (9 + 3K,)
    zeta = b_hat - b = [zeta_g, zeta_a]                                    (6,)

The covariance ``P`` is that of ``[xi, zeta]`` (15 + 3K). A foot not in contact keeps its slot
with zero rows and columns in ``P`` (so the algebra below never sees it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.spatial import skew, so3_exp

from . import kernels, lie

#: world gravity, m/s^2 (z up)
GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class InEKFNoise:
    """Noise model of the filter (continuous-time densities; per-sample std = density / sqrt(dt)).

    Attributes:
        gyro: gyro white noise density, rad/s/sqrt(Hz).
        accel: accelerometer white noise density, m/s^2/sqrt(Hz).
        gyro_bias: gyro bias random walk, rad/s/sqrt(s).
        accel_bias: accelerometer bias random walk, m/s^2/sqrt(s).
        contact: velocity noise of a foot in contact (slip), m/s/sqrt(Hz).
        kinematics: std of a foot position from leg kinematics, m (isotropic).
        init_orientation, init_velocity, init_position: initial error std (rad, m/s, m).
        init_gyro_bias, init_accel_bias: initial bias std (rad/s, m/s^2).
    """

    gyro: float = 1e-4
    accel: float = 2e-3
    gyro_bias: float = 1e-5
    accel_bias: float = 1e-4
    contact: float = 0.05
    kinematics: float = 0.005
    init_orientation: float = 0.01
    init_velocity: float = 0.05
    init_position: float = 0.001
    init_gyro_bias: float = 0.005
    init_accel_bias: float = 0.05

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"InEKFNoise.{name} must be a finite number > 0, got {value!r}")


class ContactInEKF:
    """The filter on the IMU frame; feet enter as body-frame positions from leg kinematics.

    Args:
        n_feet: K, the number of contact slots.
        noise: :class:`InEKFNoise` (fixed at construction).
        gravity: (3,) world gravity, m/s^2.
        compiled: :meth:`step` in one compiled call (:mod:`estimation.kernels`, needs numba) or with
            the numpy methods; None: compiled when numba is installed. The other methods are numpy.
    """

    def __init__(self, n_feet: int, noise: InEKFNoise | None = None, gravity: np.ndarray = GRAVITY,
                 compiled: bool | None = None) -> None:
        if int(n_feet) < 1:
            raise ValueError(f"n_feet must be >= 1, got {n_feet!r}")
        self.n_feet = k = int(n_feet)
        self.noise = noise or InEKFNoise()
        self.gravity = np.asarray(gravity, dtype=float).copy()
        self.nx = 9 + 3 * k          # group part of the error
        self.n = self.nx + 6         # with the biases
        self.bg_index = self.nx
        self.ba_index = self.nx + 3
        if compiled and not kernels.AVAILABLE:
            raise ValueError("compiled=True needs numba (pip install 'stepwise[fast]'), which is not installed")
        #: :meth:`step` runs the compiled kernel (:mod:`estimation.kernels`) instead of the numpy methods
        self.compiled = kernels.AVAILABLE if compiled is None else bool(compiled)
        self._params = kernels.params(self.noise, self.gravity)
        # the state lives in these buffers (the kernel updates them in place; the attributes
        # R, v, p, d, bg, ba, P and contact are views of them, assigned by copy)
        self._R = np.eye(3)
        self._cols = np.zeros((2 + k, 3))   # [v, p, d_1 .. d_K]
        self._b = np.zeros(6)                # [b_g, b_a]
        self._P = np.zeros((self.n, self.n))
        self._contact = np.zeros(k, dtype=bool)
        self._A = np.zeros((self.n, self.n))
        self._A[3:6, 0:3] = skew(self.gravity)
        self._A[6:9, 3:6] = np.eye(3)
        self._eye = np.eye(self.n)
        self.initialize(np.eye(3), np.zeros(3), np.zeros(3))
        if self.compiled:
            self._warm_up()

    # the state's views (assignment copies into the buffers)
    R = property(lambda self: self._R, lambda self, x: self._R.__setitem__(..., x), doc="(3, 3) world from IMU.")
    v = property(lambda self: self._cols[0], lambda self, x: self._cols[0].__setitem__(..., x),
                 doc="(3,) IMU velocity, world, m/s.")
    p = property(lambda self: self._cols[1], lambda self, x: self._cols[1].__setitem__(..., x),
                 doc="(3,) IMU position, world, m.")
    d = property(lambda self: self._cols[2:], lambda self, x: self._cols[2:].__setitem__(..., x),
                 doc="(K, 3) contact points, world, m (0 for a slot not in contact).")
    bg = property(lambda self: self._b[0:3], lambda self, x: self._b[0:3].__setitem__(..., x),
                  doc="(3,) gyro bias, IMU frame, rad/s.")
    ba = property(lambda self: self._b[3:6], lambda self, x: self._b[3:6].__setitem__(..., x),
                  doc="(3,) accelerometer bias, IMU frame, m/s^2.")
    P = property(lambda self: self._P, lambda self, x: self._P.__setitem__(..., x),
                 doc="(15 + 3K, 15 + 3K) covariance of [xi, zeta].")
    contact = property(lambda self: self._contact, lambda self, x: self._contact.__setitem__(..., x),
                       doc="(K,) bool, the slots in contact.")

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernel on a copy of the state."""
        k = self.n_feet
        kernels.filter_tick(self._P.copy(), self._R.copy(), self._cols.copy(), self._b.copy(),
                            np.zeros(k, dtype=bool), np.ones(k, dtype=bool), np.zeros((k, 3)), np.zeros(3),
                            np.zeros(3), 1e-3, self._params)

    # ------------------------------------------------------------------ state
    def initialize(self, rot: np.ndarray, v: np.ndarray, p: np.ndarray, gyro_bias: np.ndarray | None = None,
                   accel_bias: np.ndarray | None = None) -> None:
        """Set the state (no contact) and the initial covariance of :class:`InEKFNoise`.

        Args: rot (3, 3) world from IMU; v, p (3,) world; biases (3,) IMU frame (default 0).
        """
        nz = self.noise
        self.R = rot
        self.v = v
        self.p = p
        self.d = 0.0
        self.contact = False
        self.bg = 0.0 if gyro_bias is None else gyro_bias
        self.ba = 0.0 if accel_bias is None else accel_bias
        diag = np.zeros(self.n)
        diag[0:3] = nz.init_orientation ** 2
        diag[3:6] = nz.init_velocity ** 2
        diag[6:9] = nz.init_position ** 2
        diag[self.bg_index:self.bg_index + 3] = nz.init_gyro_bias ** 2
        diag[self.ba_index:self.ba_index + 3] = nz.init_accel_bias ** 2
        self.P = np.diag(diag)
        self._contact_changed()

    def step(self, gyro: np.ndarray, accel: np.ndarray, dt: float, contact: np.ndarray,
             feet_body: np.ndarray) -> None:
        """One tick: :meth:`propagate` over dt (none for dt <= 0), :meth:`set_contacts`,
        :meth:`correct`; compiled into one call when :attr:`compiled` (the same maths).

        Args: gyro, accel (3,) IMU frame; dt s; contact (K,) bool; feet_body (K, 3) IMU frame.
        """
        if self.compiled:
            c = np.ascontiguousarray  # (one layout: one compiled specialization)
            contact = c(contact, dtype=bool)
            if contact.shape != (self.n_feet,):
                raise ValueError(f"contact must have shape ({self.n_feet},), got {contact.shape}")
            kernels.filter_tick(self._P, self._R, self._cols, self._b, self._contact, contact,
                                c(feet_body, dtype=float), c(gyro, dtype=float), c(accel, dtype=float), float(dt),
                                self._params)
            if self._contact.tobytes() != self._contact_key:  # (the numpy methods' matrices)
                self._contact_changed()
            return
        if dt > 0:
            self.propagate(gyro, accel, dt)
        self.set_contacts(contact, feet_body)
        self.correct(feet_body)

    @property
    def cols(self) -> np.ndarray:
        """(2 + K, 3) the vector columns ``[v, p, d_1 .. d_K]`` of X (a copy)."""
        return self._cols.copy()

    def active_indices(self) -> np.ndarray:
        """Indices into ``P`` of the tracked error (inactive foot slots left out)."""
        idx = list(range(9))
        for j in np.flatnonzero(self.contact):
            idx += range(9 + 3 * j, 12 + 3 * j)
        return np.array(idx + list(range(self.nx, self.n)))

    def _process_diagonal(self) -> np.ndarray:
        """The diagonal of ``Q_c`` other than the gyro term (see :meth:`propagate`)."""
        nz = self.noise
        q = np.zeros(self.n)
        q[3:6] = nz.accel ** 2
        for j in np.flatnonzero(self.contact):
            q[9 + 3 * j:12 + 3 * j] = nz.contact ** 2
        q[self.bg_index:self.bg_index + 3] = nz.gyro_bias ** 2
        q[self.ba_index:self.ba_index + 3] = nz.accel_bias ** 2
        return q

    # ------------------------------------------------------------------ propagation
    def propagate(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> None:
        """IMU propagation over dt (s) with the gyro (3,) rad/s and accelerometer (specific force,
        3,) m/s^2 readings in the IMU frame.

        Mean (explicit Euler, the inputs held over dt; ``w = gyro - b_g``, ``a = accel - b_a``)::

            R+ = R Exp(w dt),  v+ = v + (R a + g) dt,  p+ = p + v dt + (R a + g) dt^2 / 2,  d+ = d

        Error dynamics (model ``dR/dt = R [w_true + n_g]x``, ``dv/dt = R (a_true + n_a) + g``,
        ``dp/dt = v``, ``dd_j/dt = R n_dj``, ``db/dt = n_b``; first order in the error)::

            dxi/dt = A xi + G n,  with the non-zero blocks of A
                A[v, phi] = [g]x,   A[p, v] = I,
                A[phi, b_g] = -R,  A[v, b_g] = -[v]x R,  A[p, b_g] = -[p]x R,  A[d_j, b_g] = -[d_j]x R,
                A[v, b_a] = -R

        (the group part does not depend on the state: the log-linear property; only the bias
        columns do). The noise enters as ``Ad_X [n_g, n_a, 0, n_d]`` and ``-n_b``, so with
        isotropic densities ``Q_c = s_g^2 M M^T + diag(s_a^2 I_v, s_d^2 I_d, s_bg^2 I, s_ba^2 I)``
        where ``M = [R; [v]x R; [p]x R; [d_j]x R] = -A[:, b_g]``. Discretization::

            Phi = I + A dt + (A dt)^2 / 2,   P+ = Phi (P + Q_c dt) Phi^T

        (``Q_d = Phi Q_c Phi^T dt``, the usual first-order rule).
        """
        A = self.error_dynamics()
        rot, v, p = self.R, self.v, self.p
        bg = self.bg_index
        adt = A * dt
        phi = self._eye + adt + 0.5 * (adt @ adt)
        m = A[:self.nx, bg:bg + 3]
        q = self._q_const.copy()
        q[:self.nx, :self.nx] += self.noise.gyro ** 2 * (m @ m.T)
        self.P = phi @ (self.P + q * dt) @ phi.T
        acc = rot @ (accel - self.ba) + self.gravity
        self.p = p + v * dt + (0.5 * dt * dt) * acc
        self.v = v + acc * dt
        self.R = rot @ so3_exp((gyro - self.bg) * dt)

    def error_dynamics(self) -> np.ndarray:
        """(15 + 3K, 15 + 3K) the matrix A of :meth:`propagate` at the current estimate."""
        rot = self.R
        A = self._A
        bg = self.bg_index
        A[0:3, bg:bg + 3] = -rot
        # rows v, p, d_j of the b_g column: -[x]x R for x = v, p, d_j (0 for a free slot: d_j = 0)
        x = np.vstack([self.v, self.p, self.d])
        cross = np.cross(x[:, None, :], rot.T[None, :, :])  # [i, c] = x_i x R[:, c]
        A[3:self.nx, bg:bg + 3] = -cross.transpose(0, 2, 1).reshape(-1, 3)
        A[3:6, self.ba_index:self.ba_index + 3] = -rot
        return A

    def transition(self, dt: float) -> np.ndarray:
        """The discrete transition ``Phi = I + A dt + (A dt)^2 / 2`` (15 + 3K, 15 + 3K) of :meth:`propagate`."""
        adt = self.error_dynamics() * dt
        return self._eye + adt + 0.5 * (adt @ adt)

    # ------------------------------------------------------------------ contacts
    def set_contacts(self, contact: np.ndarray, feet_body: np.ndarray) -> None:
        """Add the feet that touched down and remove those that lifted off.

        A new contact j gets ``d_j = p + R s_j`` (``s_j`` (3,) the foot in the IMU frame from leg
        kinematics); its error is ``xi_dj = xi_p + R (s_meas - s_true)`` (the rotation error
        cancels in the right-invariant error), so its covariance rows copy those of ``xi_p`` and
        its diagonal block gains ``s_kin^2 I``. A removed contact is marginalized out: its rows
        and columns of ``P`` are zeroed.

        Args:
            contact: (K,) bool, the feet in contact now.
            feet_body: (K, 3) foot positions in the IMU frame, m.
        """
        contact = np.asarray(contact, dtype=bool)
        if contact.shape != (self.n_feet,):
            raise ValueError(f"contact must have shape ({self.n_feet},), got {contact.shape}")
        if np.array_equal(contact, self.contact):
            return
        P = self.P
        for j in range(self.n_feet):
            s = 9 + 3 * j
            if self.contact[j] and not contact[j]:
                P[s:s + 3, :] = 0.0
                P[:, s:s + 3] = 0.0
                self.d[j] = 0.0
            elif contact[j] and not self.contact[j]:
                self.d[j] = self.p + self.R @ feet_body[j]
                P[s:s + 3, :] = P[6:9, :]
                P[:, s:s + 3] = P[:, 6:9]
                P[s:s + 3, s:s + 3] = P[6:9, 6:9] + self.noise.kinematics ** 2 * np.eye(3)
        self.contact = contact
        self._contact_changed()

    def _contact_changed(self) -> None:
        """Matrices that depend only on which feet are in contact: Q_c's constant part, H, N."""
        self._contact_key = self._contact.tobytes()
        self._q_const = np.diag(self._process_diagonal())
        feet = np.flatnonzero(self.contact)
        self._feet_in_contact = feet
        self._H = np.zeros((3 * len(feet), self.n))
        for r, j in enumerate(feet):
            self._H[3 * r:3 * r + 3, 6:9] = np.eye(3)
            self._H[3 * r:3 * r + 3, 9 + 3 * j:12 + 3 * j] = -np.eye(3)
        self._N = self.noise.kinematics ** 2 * np.eye(3 * len(feet))

    # ------------------------------------------------------------------ correction
    def correct(self, feet_body: np.ndarray) -> None:
        """Leg-kinematics correction with the feet in contact.

        Measurement (right-invariant form ``Y = X^-1 b``): the foot in the IMU frame,
        ``s_j = R^T (d_j - p) + n_s``. Innovation and its linearization::

            z_j = R_hat s_j + p_hat - d_hat_j  ~=  xi_p - xi_dj + R_hat n_s
            H_j = [0, 0, I, .., -I (at d_j), .., 0 | 0, 0],   N_j = s_kin^2 I

        (H is constant and N isotropic: the rotation error does not enter). Update::

            S = H P H^T + N,  K = P H^T S^-1,  delta = K z,
            X+ = exp(-delta_X) X,   b+ = b - delta_b,   P+ = (I - K H) P

        (``eta+ = exp(-delta) eta ~= exp(xi - delta)``; P symmetrized afterwards).

        Args:
            feet_body: (K, 3) foot positions in the IMU frame (rows of feet not in contact ignored).
        """
        feet = self._feet_in_contact
        m = len(feet)
        if m == 0:
            return
        H = self._H
        z = (feet_body[feet] @ self.R.T + self.p - self.d[feet]).ravel()
        ph = self.P @ H.T
        S = H @ ph + self._N
        gain = np.linalg.solve(S, ph.T).T
        delta = gain @ z
        self.apply_correction(delta)
        self.P = self.P - gain @ ph.T
        self.P = 0.5 * (self.P + self.P.T)

    def apply_correction(self, delta: np.ndarray) -> None:
        """``X <- exp(-delta_X) X``, ``b <- b - delta_b`` for a correction delta (15 + 3K,)."""
        er, ecols = lie.exp(-delta[:self.nx])
        self.R = er @ self.R
        self.v = er @ self.v + ecols[0]
        self.p = er @ self.p + ecols[1]
        for j in np.flatnonzero(self.contact):
            self.d[j] = er @ self.d[j] + ecols[2 + j]
        self.bg = self.bg - delta[self.bg_index:self.bg_index + 3]
        self.ba = self.ba - delta[self.ba_index:self.ba_index + 3]
        # keep R a rotation (the exponential does; repeated products drift by rounding only)

    # ------------------------------------------------------------------ consistency
    def error(self, rot: np.ndarray, v: np.ndarray, p: np.ndarray, d: np.ndarray, bg: np.ndarray,
              ba: np.ndarray) -> np.ndarray:
        """The error (15 + 3K,) ``[log(X_hat X^-1), b_hat - b]`` of this estimate against a true
        state (rot (3, 3), v, p (3,), d (K, 3), biases (3,)); inactive slots are 0."""
        true_cols = np.vstack([v, p, np.where(self.contact[:, None], d, 0.0)])
        eta = lie.compose((self.R, self.cols), lie.inverse((np.asarray(rot), true_cols)))
        xi = lie.log(*eta)
        for j in np.flatnonzero(~self.contact):
            xi[9 + 3 * j:12 + 3 * j] = 0.0
        return np.concatenate([xi, self.bg - bg, self.ba - ba])

    def nees(self, error: np.ndarray) -> float:
        """Normalized estimation error squared ``e^T P^-1 e`` over the tracked components."""
        idx = self.active_indices()
        e = error[idx]
        return float(e @ np.linalg.solve(self.P[np.ix_(idx, idx)], e))
