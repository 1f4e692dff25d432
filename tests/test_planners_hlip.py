"""H-LIP S2S model, orbits, gains, step limits and pre-impact prediction."""

import math

import numpy as np
import pytest

from planners import (
    HLIPModel,
    S2SModel,
    Stance,
    StepLimits,
    deadbeat_gain,
    is_controllable,
    lqr_gain,
    p1_orbit_state,
    p2_orbit_states,
    p2_step_sizes,
)


def rk4(f, x, duration, n):
    h = duration / n
    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def lip_step(hlip: HLIPModel, x, u, n=2000):
    """One step of the H-LIP integrated numerically: DSP -> pivot switch -> SSP."""
    lam2 = hlip.g / hlip.z0
    x = rk4(lambda s: np.array([s[1], 0.0]), np.asarray(x, float), hlip.t_dsp, 10) if hlip.t_dsp else np.asarray(x, float)
    x = x - np.array([u, 0.0])
    return rk4(lambda s: np.array([s[1], lam2 * s[0]]), x, hlip.t_ssp, n)


@pytest.mark.parametrize("z0, t_ssp, t_dsp", [(0.75, 0.3, 0.0), (0.75, 0.3, 0.1), (0.65, 0.4, 0.05), (1.0, 0.25, 0.2)])
def test_s2s_matrices_match_rk4(z0, t_ssp, t_dsp):
    hlip = HLIPModel(z0, t_ssp, t_dsp)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = rng.normal(size=2) * [0.1, 0.5], rng.normal() * 0.3
        np.testing.assert_allclose(hlip.A @ x + hlip.B * u, lip_step(hlip, x, u), atol=1e-10, rtol=0)


def test_reference_example_values():
    hlip = HLIPModel(0.75, 0.3)
    assert hlip.lam == pytest.approx(3.616628, abs=1e-6)
    np.testing.assert_allclose(hlip.A, [[1.648656, 0.362423], [4.740496, 1.648656]], atol=1e-6)
    np.testing.assert_allclose(hlip.B, [-1.648656, -4.740496], atol=1e-6)
    np.testing.assert_allclose(hlip.deadbeat_gain(), [1.0, 0.347781], atol=1e-6)
    orbit = hlip.p1_orbit(0.5)
    np.testing.assert_allclose(orbit.x, [0.075, 0.548114], atol=1e-6)
    assert orbit.u == pytest.approx(0.15)


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
@pytest.mark.parametrize("v_des", [-0.4, 0.0, 0.5, 1.0])
def test_p1_closed_form_agrees_with_orbital_line(v_des, t_dsp):
    hlip = HLIPModel(0.75, 0.3, t_dsp)
    orbit = hlip.p1_orbit(v_des)  # orbital line: p = v / sigma1
    x = p1_orbit_state(hlip.model, v_des * hlip.period)  # (I - A)^-1 B u
    np.testing.assert_allclose(x, orbit.x, atol=1e-12)
    assert x[0] == pytest.approx(x[1] / hlip.sigma1)
    np.testing.assert_allclose(lip_step(hlip, x, orbit.u), x, atol=1e-10)  # a true period-1 orbit


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
@pytest.mark.parametrize("v_des, width", [(0.0, 0.3), (0.3, 0.3), (-0.2, 0.25)])
def test_p2_closed_form_agrees_with_orbital_lines(v_des, width, t_dsp):
    hlip = HLIPModel(0.65, 0.4, t_dsp)
    orbit = hlip.p2_orbit(v_des, width)
    assert orbit.u_left + orbit.u_right == pytest.approx(2 * v_des * hlip.period)
    assert orbit.u_left < 0 < orbit.u_right  # left stance steps to the right
    # identical left/right model: x_L = (I - A^2)^-1 (A B u_L + B u_R), x_R = A x_L + B u_L
    A, B = hlip.A, hlip.B
    x_left = np.linalg.solve(np.eye(2) - A @ A, A @ B * orbit.u_left + B * orbit.u_right)
    np.testing.assert_allclose(orbit.x_left, x_left, atol=1e-12)
    np.testing.assert_allclose(orbit.x_right, A @ x_left + B * orbit.u_left, atol=1e-12)
    # leg-dependent formula with identical models
    xl, xr = p2_orbit_states(hlip.model, hlip.model, orbit.u_left, orbit.u_right)
    np.testing.assert_allclose(xl, orbit.x_left, atol=1e-12)
    np.testing.assert_allclose(xr, orbit.x_right, atol=1e-12)
    # both pre-impact states lie on one line of slope sigma2 (offset fixed by the P1 part)
    v1 = hlip.p1_orbit(v_des).x[1]
    d2 = v1 * (1 / hlip.sigma1 - 1 / hlip.sigma2)
    for x in (orbit.x_left, orbit.x_right):
        assert x[0] == pytest.approx(x[1] / hlip.sigma2 + d2, abs=1e-12)
    # and it is a true period-2 orbit of the continuous model
    np.testing.assert_allclose(lip_step(hlip, orbit.x_left, orbit.u_left), orbit.x_right, atol=1e-10)
    np.testing.assert_allclose(lip_step(hlip, orbit.x_right, orbit.u_right), orbit.x_left, atol=1e-10)


def test_p2_leg_dependent_orbit_is_periodic():
    rng = np.random.default_rng(3)
    hlip = HLIPModel(0.65, 0.4)
    left = S2SModel(hlip.A * (1 + 0.2 * rng.normal(size=(2, 2))), hlip.B * 0.9, [0.01, -0.05])
    right = S2SModel(hlip.A * (1 + 0.2 * rng.normal(size=(2, 2))), hlip.B * 1.1, [-0.02, 0.03])
    u_left, u_right = p2_step_sizes(0.2, hlip.period, 0.3)
    xl, xr = p2_orbit_states(left, right, u_left, u_right)
    np.testing.assert_allclose(left.next_state(xl, u_left), xr, atol=1e-12)
    np.testing.assert_allclose(right.next_state(xr, u_right), xl, atol=1e-12)


def test_deadbeat_gains_make_closed_loop_nilpotent():
    rng = np.random.default_rng(1)
    n_tested = 0
    while n_tested < 200:
        A, B = rng.normal(size=(2, 2)) * 2, rng.normal(size=2)
        if not is_controllable(A, B, 1e6):
            continue
        N = A + np.outer(B, deadbeat_gain(A, B))
        scale = 1 + np.abs(A).max() ** 2 + np.abs(N).max() ** 2
        assert np.abs(N @ N).max() < 1e-10 * scale
        n_tested += 1


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
def test_hlip_closed_form_deadbeat_equals_ackermann(t_dsp):
    hlip = HLIPModel(0.75, 0.3, t_dsp)
    K = hlip.deadbeat_gain()
    np.testing.assert_allclose(K, deadbeat_gain(hlip.A, hlip.B), atol=1e-12)
    N = hlip.A + np.outer(hlip.B, K)
    np.testing.assert_allclose(N @ N, 0.0, atol=1e-12)


def test_deadbeat_rejects_uncontrollable_pair():
    with pytest.raises(ValueError, match="not controllable"):
        deadbeat_gain(np.eye(2), np.array([1.0, 0.0]))


def test_lqr_gain_solves_riccati_and_stabilises():
    hlip = HLIPModel(0.75, 0.3)
    A, B = hlip.A, hlip.B
    K = lqr_gain(A, B, np.eye(2), 10.0)
    assert max(abs(np.linalg.eigvals(A + np.outer(B, K)))) < 1
    # K is the optimum: P from the Riccati recursion under this gain is its fixed point
    P = np.eye(2)
    for _ in range(2000):
        P = A.T @ P @ A - np.outer(A.T @ P @ B, B @ P @ A) / (10.0 + B @ P @ B) + np.eye(2)
    np.testing.assert_allclose(K, -(B @ P @ A) / (10.0 + B @ P @ B), atol=1e-9)


def test_predict_pre_impact_matches_integration():
    hlip = HLIPModel(0.75, 0.3)
    lam2 = hlip.g / hlip.z0
    x = np.array([-0.05, 0.4])
    for t in (0.0, 0.1, 0.25):
        expected = rk4(lambda s: np.array([s[1], lam2 * s[0]]), x, hlip.t_ssp - t, 2000)
        np.testing.assert_allclose(hlip.predict_pre_impact(x, t), expected, atol=1e-10)
    np.testing.assert_allclose(hlip.predict_pre_impact(x, 0.35), x)  # late impact: now
    # from the start of the step, the prediction is the S2S map without the DSP
    x_plus = np.array([-0.075, 0.548114])
    np.testing.assert_allclose(hlip.predict_pre_impact(x_plus, 0.0), hlip.ssp_transition(hlip.t_ssp) @ x_plus)


def test_predict_pre_impact_about_a_shifted_pivot_matches_the_forced_lip():
    """A steady force F on the LIP (p'' = lam^2 p + F / m) is the flow about a pivot moved by
    d = F z0 / (m g): the prediction with ``pivot_shift=d`` is the forced LIP's, the plain one is not."""
    hlip = HLIPModel(0.75, 0.3)
    lam2 = hlip.g / hlip.z0
    mass, force = 33.3, 50.0
    d = force / (mass * lam2)
    assert d == pytest.approx(force * hlip.z0 / (mass * hlip.g))
    x = np.array([0.12, -0.3])
    for t in (0.0, 0.1, 0.25):
        forced = rk4(lambda s: np.array([s[1], lam2 * s[0] + force / mass]), x, hlip.t_ssp - t, 2000)
        np.testing.assert_allclose(hlip.predict_pre_impact(x, t, pivot_shift=d), forced, atol=1e-10)
        if t < 0.25:
            assert abs(hlip.predict_pre_impact(x, t)[1] - forced[1]) > 0.05
    np.testing.assert_allclose(hlip.predict_pre_impact(x, 0.35, pivot_shift=d), x, atol=1e-15)  # late impact: now
    with pytest.raises(ValueError, match="pivot_shift"):
        hlip.predict_pre_impact(x, 0.0, pivot_shift=float("nan"))


def test_step_limits():
    limits = StepLimits()
    assert limits.clip_sagittal(1.4) == 1.0 and limits.clip_sagittal(-3) == -1.0 and limits.clip_sagittal(0.2) == 0.2
    assert limits.clip_lateral(-0.3, Stance.LEFT) == -0.3
    assert limits.clip_lateral(0.2, "left") == pytest.approx(-0.06)  # wrong side -> innermost allowed
    assert limits.clip_lateral(-0.9, Stance.LEFT) == pytest.approx(-0.6)
    assert limits.clip_lateral(0.01, Stance.RIGHT) == pytest.approx(0.06)
    assert limits.clip_lateral(0.7, "right") == pytest.approx(0.6)
    custom = StepLimits(sagittal_max=0.5, lateral_min=0.1, lateral_max=0.4)
    assert custom.clip_sagittal(0.7) == 0.5 and custom.clip_lateral(0.05, "right") == pytest.approx(0.1)


def test_orbital_slopes():
    hlip = HLIPModel(0.75, 0.3)
    a = hlip.lam * hlip.t_ssp / 2
    assert hlip.sigma1 == pytest.approx(hlip.lam / math.tanh(a))
    assert hlip.sigma2 == pytest.approx(hlip.lam * math.tanh(a))


def test_predict_pre_impact_at_an_expected_impact_time():
    hlip = HLIPModel(0.65, 0.4)
    x = np.array([-0.05, 0.3])
    np.testing.assert_allclose(hlip.predict_pre_impact(x, 0.1, t_impact=0.35), hlip.ssp_transition(0.25) @ x)
    np.testing.assert_allclose(hlip.predict_pre_impact(x, 0.1, t_impact=0.4), hlip.predict_pre_impact(x, 0.1))
    np.testing.assert_allclose(hlip.predict_pre_impact(x, 0.36, t_impact=0.35), x)  # past it: now
    with pytest.raises(ValueError, match="t_impact"):
        hlip.predict_pre_impact(x, 0.1, t_impact=-0.3)


def test_bias_fixed_point_is_where_the_biased_loop_settles():
    """E4's formula: x_e = (I - A - B K)^-1 (B K b - B K x^H + B u^H + C), checked by iterating."""
    import planners

    hlip = planners.HLIPModel(0.75, 0.3)
    model = planners.S2SModel(hlip.A, hlip.B, np.array([0.01, 0.05]))
    K = planners.lqr_gain(model.A, model.B)
    orbit = hlip.p1_orbit(1.0)
    b = np.array([0.0, 0.4])
    x_e, u_e = planners.bias_fixed_point(model, K, orbit.x, orbit.u, b)
    x = orbit.x.copy()
    for _ in range(400):
        u = orbit.u + K @ (x + b - orbit.x)
        x = model.next_state(x, u)
    assert x == pytest.approx(x_e, abs=1e-9) and u == pytest.approx(u_e, abs=1e-9)
    # on the H-LIP itself the bias is amplified: 0.4 m/s of bias, more than 0.4 m/s of error
    _, u_h = planners.bias_fixed_point(hlip.model, K, orbit.x, orbit.u, b)
    assert u_h / hlip.period - 1.0 < -0.4
    # no bias: the orbit itself
    x0, u0 = planners.bias_fixed_point(hlip.model, K, orbit.x, orbit.u, np.zeros(2))
    assert x0 == pytest.approx(orbit.x) and u0 == pytest.approx(orbit.u)
