"""The estimators on simulated data (no engine): Lie-group maths, Jacobians by finite differences,
consistency (NEES within chi-square bounds), convergence of both filters."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.stats import chi2

from estimation import ContactInEKF, ContactKF, InEKFNoise, KFNoise
from estimation import kernels, lie
from estimation.synthetic import synthesize
from robots.spatial import so3_exp, so3_left_jacobian, so3_left_jacobian_inv, so3_log


def _random_filter(rng, n_feet=2, contact=(True, False)):
    f = ContactInEKF(n_feet)
    f.initialize(so3_exp(rng.normal(size=3)), rng.normal(size=3), rng.normal(size=3),
                 rng.normal(0, 0.01, 3), rng.normal(0, 0.1, 3))
    f.set_contacts(np.array(contact), rng.normal(size=(n_feet, 3)))
    a = rng.normal(size=(f.n, f.n))
    f.P = a @ a.T * 1e-2 + np.eye(f.n) * 1e-3
    f.set_contacts(np.zeros(n_feet, dtype=bool), np.zeros((n_feet, 3)))  # zero the slots' rows again
    f.set_contacts(np.array(contact), rng.normal(size=(n_feet, 3)))
    return f


def _truth_from_error(f, xi):
    """The true state whose error against f is xi: X = exp(xi)^-1 X_hat, b = b_hat - zeta."""
    e = lie.exp(xi[:f.nx])
    rot, cols = lie.compose(lie.inverse(e), (f.R, f.cols))
    return rot, cols, f.bg - xi[f.bg_index:f.bg_index + 3], f.ba - xi[f.ba_index:f.ba_index + 3]


def test_so3_maths_agree_with_pinocchio():
    rng = np.random.default_rng(0)
    for _ in range(20):
        phi = rng.normal(size=3)
        phi *= rng.choice([1e-8, 1e-3, 1.0, 3.0]) / np.linalg.norm(phi)  # angles below pi
        assert np.allclose(so3_exp(phi), pin.exp3(phi), atol=1e-12)
        assert np.allclose(so3_log(so3_exp(phi)), phi, atol=1e-10)
        assert np.allclose(so3_left_jacobian(phi) @ so3_left_jacobian_inv(phi), np.eye(3), atol=1e-10)
        # J_l: exp(phi + d) ~= exp(J_l d) exp(phi)
        d = rng.normal(size=3) * 1e-6
        lhs = so3_exp(phi + d) @ so3_exp(phi).T
        assert np.allclose(so3_log(lhs), so3_left_jacobian(phi) @ d, atol=1e-11)
    assert np.allclose(so3_log(so3_exp(np.array([0.0, 0.0, np.pi - 1e-6]))), [0, 0, np.pi - 1e-6], atol=1e-6)


def test_lie_exp_log_adjoint():
    rng = np.random.default_rng(1)
    for n in (2, 4):
        xi = rng.normal(size=3 + 3 * n)
        rot, cols = lie.exp(xi)
        assert np.allclose(lie.log(rot, cols), xi, atol=1e-10)
        x = (so3_exp(rng.normal(size=3)), rng.normal(size=(n, 3)))
        small = rng.normal(size=3 + 3 * n) * 0.3
        lhs = lie.compose(lie.compose(x, lie.exp(small)), lie.inverse(x))
        assert np.allclose(lie.log(*lhs), lie.adjoint(*x) @ small, atol=1e-10)


@pytest.mark.parametrize("dt", [1e-3, 1e-4])
@pytest.mark.parametrize("contact", [(True, False), (True, True), (False, False)])
def test_propagation_transition_matches_finite_differences(contact, dt):
    """Phi of propagate against the exact error map of the mean equations, column by column: they
    differ by O(dt^2) only (the Euler mean against the second-order Phi), so every O(dt) entry of A
    is right."""
    rng = np.random.default_rng(2)
    f = _random_filter(rng, 2, contact)
    gyro, accel = rng.normal(size=3), rng.normal(size=3) * 3
    phi = f.transition(dt)
    eps = 1e-6
    fd = np.zeros_like(phi)
    active = f.active_indices()
    for i in active:
        xi = np.zeros(f.n)
        xi[i] = eps
        rot, cols, bg, ba = _truth_from_error(f, xi)
        g = ContactInEKF(2)  # the truth, propagated noise-free with its own biases
        g.initialize(rot, cols[0], cols[1], bg, ba)
        g.d = cols[2:].copy()
        g.contact = f.contact.copy()
        h = ContactInEKF(2)
        h.initialize(f.R, f.v, f.p, f.bg, f.ba)
        h.d, h.contact = f.d.copy(), f.contact.copy()
        for s in (g, h):
            s.propagate(gyro, accel, dt)
        fd[:, i] = h.error(g.R, g.v, g.p, g.d, g.bg, g.ba) / eps
    sub = np.ix_(active, active)
    assert np.abs(fd[sub] - phi[sub]).max() < 20.0 * dt * dt  # the entries off the identity are O(dt)
    assert np.abs(phi[sub] - np.eye(len(active))).max() > 0.5 * dt  # (and not all zero)


def test_kinematic_measurement_jacobian_matches_finite_differences():
    """z = R_hat s_true + p_hat - d_hat ~= H xi, H = [0, 0, I, .., -I at d_j, ..]."""
    rng = np.random.default_rng(3)
    f = _random_filter(rng, 2, (True, True))
    eps = 1e-6
    for i in range(f.n):
        xi = np.zeros(f.n)
        xi[i] = eps
        rot, cols, _, _ = _truth_from_error(f, xi)
        for j in range(2):
            s_true = rot.T @ (cols[2 + j] - cols[1])
            z = f.R @ s_true + f.p - f.d[j]
            h = np.zeros(f.n)
            h_rows = np.zeros((3, f.n))
            h_rows[:, 6:9] = np.eye(3)
            h_rows[:, 9 + 3 * j:12 + 3 * j] = -np.eye(3)
            h = h_rows[:, i]
            assert np.allclose(z / eps, h, atol=1e-5), (i, j)


def test_touchdown_error_copies_the_position_error():
    """A new contact d_hat = p_hat + R_hat s: its error is xi_p (rotation error cancels)."""
    rng = np.random.default_rng(4)
    f = _random_filter(rng, 2, (True, False))
    s = rng.normal(size=3)
    for i in range(f.n):
        xi = np.zeros(f.n)
        xi[i] = 1e-6
        rot, cols, _, _ = _truth_from_error(f, xi)
        d_true = cols[1] + rot @ s
        d_hat = f.p + f.R @ s
        eta_d = d_hat - (f.R @ rot.T) @ d_true   # the d column of X_hat X^-1
        assert np.allclose(eta_d / 1e-6, xi[6:9] / 1e-6, atol=1e-5), i


COMPILED = [False, pytest.param(True, marks=pytest.mark.skipif(not kernels.AVAILABLE, reason="numba not installed"))]


def _run_inekf(run, noise, rng, perturb=True, compiled=False):
    f = ContactInEKF(run.contact.shape[1], noise, compiled=compiled)
    f.initialize(run.R[0], run.v[0], run.p[0], run.bg[0], run.ba[0])
    if perturb:  # the initial error drawn from P0
        xi0 = rng.normal(size=f.n) * np.sqrt(np.diag(f.P))
        er, ec = lie.exp(xi0[:f.nx])
        f.R, f.v, f.p = er @ run.R[0], er @ run.v[0] + ec[0], er @ run.p[0] + ec[1]
        f.bg = run.bg[0] + xi0[f.bg_index:f.bg_index + 3]
        f.ba = run.ba[0] + xi0[f.ba_index:f.ba_index + 3]
    return f


@pytest.mark.parametrize("compiled", COMPILED)
def test_inekf_is_consistent_nees_within_chi_square_bounds(compiled):
    """Monte Carlo NEES: 16 runs of 2 s; at every checked tick the summed NEES of the runs lies
    within the two-sided 99.9 % chi-square bounds of its degrees of freedom, and its mean per
    degree of freedom over all checks within [0.8, 1.25] (numpy methods and compiled tick)."""
    noise = InEKFNoise()
    runs, duration, dt = 16, 2.0, 1e-3
    checks = (250, 600, 1000, 1400, 1999)
    total = {k: [0.0, 0] for k in checks}
    for r in range(runs):
        rng = np.random.default_rng(100 + r)
        run = synthesize(duration, dt, noise, rng, n_feet=2)
        f = _run_inekf(run, noise, rng, compiled=compiled)
        for k in range(len(run.gyro)):
            if k:  # propagate over the last tick, contacts, correction
                f.step(run.gyro[k - 1], run.accel[k - 1], dt, run.contact[k], run.feet_body[k])
            else:
                f.step(np.zeros(3), np.zeros(3), 0.0, run.contact[k], run.feet_body[k])
            if k in total:
                e = f.error(run.R[k], run.v[k], run.p[k], run.d[k], run.bg[k], run.ba[k])
                total[k][0] += f.nees(e)
                total[k][1] += len(f.active_indices())
    ratios = []
    for k, (s, dof) in total.items():
        lo, hi = chi2.ppf(0.0005, dof), chi2.ppf(0.9995, dof)
        assert lo < s < hi, f"tick {k}: summed NEES {s:.1f} outside [{lo:.1f}, {hi:.1f}] ({dof} dof)"
        ratios.append(s / dof)
    assert 0.8 < np.mean(ratios) < 1.25, ratios


def test_inekf_nees_catches_a_wrong_noise_model():
    """The same check fails for a filter that trusts its kinematics 10x too much (the test can fail)."""
    truth_noise = InEKFNoise()
    wrong = InEKFNoise(kinematics=truth_noise.kinematics / 10, contact=truth_noise.contact / 10)
    rng = np.random.default_rng(7)
    run = synthesize(2.0, 1e-3, truth_noise, rng, n_feet=2)
    f = _run_inekf(run, wrong, rng, perturb=False)
    values = []
    for k in range(len(run.gyro)):
        f.set_contacts(run.contact[k], run.feet_body[k])
        f.correct(run.feet_body[k])
        if k % 100 == 99:
            e = f.error(run.R[k], run.v[k], run.p[k], run.d[k], run.bg[k], run.ba[k])
            values.append(f.nees(e) / len(f.active_indices()))
        f.propagate(run.gyro[k], run.accel[k], 1e-3)
    assert np.mean(values) > 3.0


@pytest.mark.parametrize("n_feet", [2, 4])
def test_both_filters_converge_from_a_velocity_and_tilt_error(n_feet):
    """Start 0.3 m/s and 3 deg of roll off (feet slipping little): after 3 s the InEKF is within
    0.05 m/s and 0.5 deg, the baseline (tilt from the accelerometer direction, which the body's
    acceleration bends) within 0.08 m/s and 1 deg; the InEKF's biases within 3 sigma."""
    noise = InEKFNoise(contact=0.005, kinematics=0.002)
    rng = np.random.default_rng(11)
    run = synthesize(3.0, 1e-3, noise, rng, n_feet=n_feet)
    tilt = so3_exp(np.array([np.radians(3.0), 0.0, 0.0]))
    inekf = ContactInEKF(n_feet, InEKFNoise(contact=0.005, kinematics=0.002, init_orientation=0.06,
                                            init_velocity=0.3))
    inekf.initialize(tilt @ run.R[0], run.v[0] + [0.3, 0, 0], run.p[0])
    kf = ContactKF(n_feet, KFNoise(contact=0.005, kinematics=0.002, init_velocity=0.3))
    kf.initialize(tilt @ run.R[0], run.v[0] + [0.3, 0, 0], run.p[0])
    last = len(run.gyro) - 1
    for k in range(last + 1):
        for f in (inekf, kf):
            f.set_contacts(run.contact[k], run.feet_body[k])
            f.correct(run.feet_body[k])
            if k < last:
                f.propagate(run.gyro[k], run.accel[k], 1e-3)
    for name, f, v_tol, tilt_tol in (("inekf", inekf, 0.05, 0.5), ("kf", kf, 0.08, 1.0)):
        v_err = np.linalg.norm(f.v - run.v[last])
        up_err = np.degrees(np.arccos(np.clip(f.R[2] @ run.R[last][2], -1, 1)))
        assert v_err < v_tol, (name, v_err)
        assert up_err < tilt_tol, (name, up_err)
    sd = np.sqrt(np.diag(inekf.P))
    assert np.all(np.abs(inekf.bg - run.bg[last]) < 3 * sd[inekf.bg_index:inekf.bg_index + 3])
    assert np.all(np.abs(inekf.ba - run.ba[last]) < 3 * sd[inekf.ba_index:inekf.ba_index + 3])


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("n_feet", [2, 4])
def test_compiled_tick_matches_the_numpy_methods(n_feet):
    """The compiled tick (estimation.kernels) against propagate / set_contacts / correct over 3 s of
    synthesized walking (touchdowns and lift-offs, biases, noise): the same state and covariance
    to rounding (1e-10 relative to the largest entry)."""
    noise = InEKFNoise()
    run = synthesize(3.0, 1e-3, noise, np.random.default_rng(21), n_feet=n_feet)
    fast, ref = (ContactInEKF(n_feet, noise, compiled=c) for c in (True, False))
    for f in (fast, ref):
        f.initialize(run.R[0] @ so3_exp(np.array([0.02, -0.01, 0.03])), run.v[0] + 0.1, run.p[0], run.bg[0] * 0.5,
                     run.ba[0] * 0.5)
    worst = 0.0
    for k in range(len(run.gyro)):
        for f in (fast, ref):
            f.step(run.gyro[k - 1], run.accel[k - 1], 1e-3 if k else 0.0, run.contact[k], run.feet_body[k])
        assert np.array_equal(fast.contact, ref.contact)
        for a, b in ((fast.P, ref.P), (fast.R, ref.R), (fast.cols, ref.cols), (fast.bg, ref.bg), (fast.ba, ref.ba)):
            worst = max(worst, float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300)))
    assert worst < 1e-10, worst
    assert np.abs(ref.P - ref.P.T).max() == 0.0 and np.abs(fast.P - fast.P.T).max() == 0.0


def test_compiled_needs_numba(monkeypatch):
    monkeypatch.setattr(kernels, "AVAILABLE", False)
    with pytest.raises(ValueError, match="numba"):
        ContactInEKF(2, compiled=True)
    assert ContactInEKF(2).compiled is False


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError, match="n_feet"):
        ContactInEKF(0)
    with pytest.raises(ValueError, match="kinematics"):
        InEKFNoise(kinematics=-1.0)
    with pytest.raises(ValueError, match="contact must have shape"):
        ContactInEKF(2).set_contacts(np.array([True]), np.zeros((2, 3)))
    for compiled in (False, True) if kernels.AVAILABLE else (False,):
        with pytest.raises(ValueError, match="contact must have shape"):
            ContactInEKF(2, compiled=compiled).step(np.zeros(3), np.zeros(3), 1e-3, np.array([True]), np.zeros((2, 3)))
