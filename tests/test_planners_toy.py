"""The stepping controllers on linear toy plants (method.md section 5).

A toy plant is an :class:`S2SModel` "truth": ``x+ = A x + B y + C`` driven by the actual
step ``y = D x + E u + F`` (``D = 0, E = 1, F = 0`` unless stated: actual = commanded).
Mean walking velocity is step length over step duration, ``y / T`` (P1), or
``(y_L + y_R) / (2 T)`` over a P2 period: the COM advances by exactly one step per step
on a periodic orbit. The pre-impact velocity is not the mean velocity.
"""

import logging

import numpy as np
import pytest

from planners import (
    EstimatorConfig,
    HLIPModel,
    S2SModel,
    Stance,
    Stepping3D,
    Stepping3DConfig,
    SteppingConfig,
    make_stepping_controller,
)

log = logging.getLogger(__name__)

SAG = HLIPModel(0.75, 0.3)  # sagittal: z0 = 0.75, T = 0.3
LAT = HLIPModel(0.65, 0.4)  # lateral (E1): z0 = 0.65, T = 0.4
DISTORTION = np.array([[1.2, 0.8], [1.2, 0.8]])
TOY = S2SModel(SAG.A * DISTORTION, 0.8 * SAG.B, [0.02, 0.1])


def walk(controller, plants, v_des, x0, stance=Stance.LEFT, *, measure=None, learn_measure=None):
    """Toy walking loop: one touchdown per entry of ``v_des``.

    ``plants``: truth per stance leg (dict) or one truth for both. ``measure(k, x)``: the
    state the controller sees (noise, bias); ``learn_measure(k, x, x_seen)``: the state
    reported at touchdown (default: the seen one). Returns (u_cmd, y, stances, x_true).
    """
    p2 = controller.config.orbit == "P2"
    x = np.asarray(x0, float)
    us, ys, sts, xs = [], [], [], []
    for k, v in enumerate(v_des):
        plant = plants[stance] if isinstance(plants, dict) else plants
        seen = x if measure is None else measure(k, x)
        u = controller.step_size(seen, stance, v)
        y = plant.actual_step(x, u)
        reported = seen if learn_measure is None else learn_measure(k, x, seen)
        controller.on_impact(reported, u, y, stance)
        us.append(u), ys.append(y), sts.append(stance), xs.append(x)
        x = plant.next_state(x, y)
        if not np.all(np.isfinite(x)) or np.abs(x).max() > 1e3:
            raise FloatingPointError(f"toy plant diverged at step {k}")
        if p2:
            stance = stance.other
    return np.array(us), np.array(ys), sts, np.array(xs)


def p1_velocity_error(y, v_des, period):
    return np.asarray(y) / period - np.asarray(v_des)


def p2_velocity_error(y, v_des, period):
    """Mean velocity over each pair of consecutive steps minus v_des (entry k uses steps k-1, k)."""
    y = np.asarray(y)
    return (y[1:] + y[:-1]) / (2 * period) - np.asarray(v_des)[1:]


def controller(name, hlip=SAG, **kwargs):
    return make_stepping_controller(name, SteppingConfig(hlip, **kwargs))


def last_violation(err, tol):
    """Index of the last entry with |err| >= tol (-1 if none)."""
    bad = np.flatnonzero(np.abs(err) >= tol)
    return int(bad[-1]) if bad.size else -1


# --- plain H-LIP on the toy: the reference velocity errors -------------------------------
def test_hlip_mean_velocity_error_on_toy_plant():
    ctrl = controller("hlip")
    plateaus = [0.0, 0.5, 1.0]
    v = np.repeat(plateaus, 60)
    _, y, _, _ = walk(ctrl, TOY, v, np.zeros(2))
    err = p1_velocity_error(y, v, SAG.period).reshape(3, 60)[:, -1]
    log.info("H-LIP mean velocity error at v_d = %s: %s", plateaus, np.round(err, 4))
    # method.md: 0.142, 0.422, 0.703 (measured 0.1421, 0.4224, 0.7027)
    np.testing.assert_allclose(err, [0.142, 0.422, 0.703], atol=0.005)
    # the reference is the steady step length / T, not the pre-impact velocity
    assert ctrl.n_updates == 0


# --- adaptive state tracking ---------------------------------------------------------------
def test_adaptive_state_tracking_removes_error_at_every_plateau():
    ctrl = controller("adaptive-state")
    n = 40
    v = np.repeat([0.0, 0.5, 1.0], n)
    _, y, _, xs = walk(ctrl, TOY, v, np.zeros(2))
    err = p1_velocity_error(y, v, SAG.period).reshape(3, n)
    settle_005 = [last_violation(e, 0.005) + 1 for e in err]
    settle_002 = [last_violation(e, 0.02) + 1 for e in err]
    log.info("adaptive state: steps to |err| < 0.005: %s, < 0.02: %s, final %s", settle_005, settle_002, err[:, -1])
    # measured: < 0.005 from step 13 / 15 / 13 on, < 0.02 from step 8 / 12 / 12 on
    assert max(settle_005) <= 15
    assert max(settle_002) <= 12  # method.md: "< 0.02 m/s within about 10 steps"
    assert np.abs(err[:, -1]).max() < 1e-4
    assert ctrl.n_updates == 3 * n - 1 and ctrl.n_refused == 0
    # the learned model need not equal the truth, but its target is the realised orbit
    np.testing.assert_allclose(ctrl.target(1.0), xs[-1], atol=1e-4)


def test_adaptive_state_fresh_start_at_high_speed():
    """Starting directly at 1.0 m/s from the H-LIP orbit takes longer than the plateau sequence."""
    ctrl = controller("adaptive-state")
    v = np.full(40, 1.0)
    _, y, _, _ = walk(ctrl, TOY, v, SAG.p1_orbit(1.0).x)
    err = p1_velocity_error(y, v, SAG.period)
    log.info("fresh start at 1.0 m/s: |err| < 0.005 from step %d", last_violation(err, 0.005) + 1)
    assert last_violation(err, 0.005) + 1 <= 25  # measured 22
    assert abs(err[-1]) < 1e-3


def test_zero_prediction_error_steady_state_has_desired_step():
    """At a steady state with zero prediction error u_s = u* for a deadbeat K, although the
    learned model differs from the truth."""
    ctrl = controller("adaptive-state")
    v = np.full(300, 0.5)
    u, _, _, _ = walk(ctrl, TOY, v, np.zeros(2))
    assert u[-1] == pytest.approx(0.15, abs=1e-6)
    assert np.abs(ctrl.last_prediction_error).max() < 1e-6
    learned = ctrl.model()
    assert np.abs(learned.A - TOY.A).max() > 0.05  # Theta^ != Theta*
    A, B = learned.A, learned.B
    K = ctrl.gain()
    assert np.linalg.det(np.eye(2) - A - np.outer(B, K)) == pytest.approx(1.0)


# --- estimation bias ----------------------------------------------------------------------
def test_bias_fixed_point_formula_matches_simulation():
    b = np.array([0.0, 0.4])
    v_des = 0.5
    ctrl = controller("hlip", limits=None)
    v = np.full(200, v_des)
    u, y, _, xs = walk(ctrl, TOY, v, np.zeros(2), measure=lambda k, x: x + b)
    A, B, C = TOY.A, TOY.B, TOY.C
    K = SAG.deadbeat_gain()
    orbit = SAG.p1_orbit(v_des)
    x_e = np.linalg.solve(np.eye(2) - A - np.outer(B, K),
                          np.outer(B, K) @ b - np.outer(B, K) @ orbit.x + B * orbit.u + C)
    np.testing.assert_allclose(xs[-1], x_e, atol=1e-10)
    err_bias = y[-1] / SAG.period - v_des
    _, y0, _, _ = walk(controller("hlip"), TOY, v, np.zeros(2))
    err_nobias = y0[-1] / SAG.period - v_des
    # an over-estimated velocity makes the robot step too far and walk slower:
    # measured on TOY -0.516 m/s with the bias vs +0.422 without (amplification 2.35)
    assert (err_bias - err_nobias) / b[1] == pytest.approx(-2.35, abs=0.01)


@pytest.mark.parametrize("hlip, expected", [(SAG, 1.50), (LAT, 2.07)])
def test_bias_amplification_on_hlip_truth(hlip, expected):
    """method.md: "in linear toy models 1.3x to 2.1x". Measured on the H-LIP truth itself:
    1.50x (z0 0.75, T 0.3) and 2.07x (z0 0.65, T 0.4); the distorted TOY gives 2.35x."""
    b = np.array([0.0, 0.4])
    v = np.full(100, 0.5)
    _, y, _, _ = walk(controller("hlip", hlip=hlip, limits=None), hlip.model, v, np.zeros(2),
                      measure=lambda k, x: x + b)
    amplification = -p1_velocity_error(y, v, hlip.period)[-1] / b[1]
    log.info("bias amplification on the H-LIP truth (z0 %.2f, T %.2f): %.3f", hlip.z0, hlip.t_ssp, amplification)
    assert amplification == pytest.approx(expected, abs=0.005)
    assert 1.3 <= amplification <= 2.1


@pytest.mark.parametrize("name", ["adaptive-state", "adaptive-output"])
def test_adaptive_controllers_absorb_estimation_bias(name):
    b = np.array([0.0, 0.4])
    v = np.full(150, 0.5)
    _, y, _, _ = walk(controller(name), TOY, v, np.zeros(2), measure=lambda k, x: x + b)
    assert abs(p1_velocity_error(y, v, SAG.period)[-1]) < 1e-4


# --- output tracking ----------------------------------------------------------------------
def test_output_tracking_removes_under_stepping_error():
    """Actual step y = [0.1, 0.02] x + 0.85 u - 0.02 at v_d = 0.8.

    On the H-LIP truth (as for the force case) state tracking leaves -0.1006 m/s (method.md:
    -0.10); on the distorted TOY truth it would be -0.120 m/s. Output tracking: 0.
    """
    truth = S2SModel(SAG.A, SAG.B, [0.0, 0.0], D=[0.1, 0.02], E=0.85, F=-0.02)
    v = np.concatenate([np.zeros(40), np.full(120, 0.8)])
    errors = {}
    for name in ("hlip", "adaptive-state", "adaptive-output"):
        ctrl = controller(name)
        u, y, _, _ = walk(ctrl, truth, v, np.zeros(2))
        errors[name] = p1_velocity_error(y, v, SAG.period)[-1]
        if name == "adaptive-state":
            assert u[-1] == pytest.approx(0.24, abs=1e-5)  # commanded step converges to u*
        if name == "adaptive-output":
            assert y[-1] == pytest.approx(0.24, abs=1e-5)  # actual step converges to u*
            settle = last_violation(p1_velocity_error(y, v, SAG.period)[40:], 0.005) + 1
            log.info("output tracking settles (< 0.005) %d steps after the speed change", settle)
            assert ctrl.model().E != 1.0 and ctrl.n_refused == 0
    log.info("under-stepping plant, velocity error at 0.8 m/s: %s", {k: round(e, 4) for k, e in errors.items()})
    assert errors["adaptive-state"] == pytest.approx(-0.10, abs=0.005)  # measured -0.1006
    assert abs(errors["adaptive-output"]) < 1e-4
    # on the distorted toy truth the state-tracking residual is -0.120
    toy_out = S2SModel(TOY.A, TOY.B, TOY.C, D=[0.1, 0.02], E=0.85, F=-0.02)
    _, y, _, _ = walk(controller("adaptive-state"), toy_out, v, np.zeros(2))
    assert p1_velocity_error(y, v, SAG.period)[-1] == pytest.approx(-0.120, abs=0.002)
    _, y, _, _ = walk(controller("adaptive-output"), toy_out, v, np.zeros(2))
    assert abs(p1_velocity_error(y, v, SAG.period)[-1]) < 1e-4


def test_feedforward_for_zero_and_nonzero_reference():
    model = S2SModel(TOY.A, TOY.B, TOY.C, D=[0.1, 0.02], E=0.85, F=-0.02)
    from planners import deadbeat_gain, p1_output_feedforward

    K = deadbeat_gain(model.A, model.B)
    for r in (0.0, 0.24, -0.1):
        k_f, b_f = p1_output_feedforward(model, K, r)
        if r == 0.0:
            assert k_f == 0.0 and b_f != 0.0
        else:
            assert b_f == 0.0 and k_f != 0.0
        x = np.zeros(2)
        for _ in range(10):  # deadbeat: exact after two steps
            u = K @ x + k_f * r + b_f
            y = model.actual_step(x, u)
            x = model.next_state(x, u)
        assert y == pytest.approx(r, abs=1e-12)
    # through the controller: stepping in place uses b_f, walking uses k_f
    ctrl = controller("adaptive-output")
    assert ctrl.feedforward(0.0) == (0.0, 0.0)  # H-LIP init, C = F = 0: nothing to add
    v = np.full(30, 0.0)
    walk(ctrl, model, v, np.zeros(2))
    k_f, b_f = ctrl.feedforward(0.0)
    assert k_f == 0.0 and b_f != 0.0
    k_f, b_f = ctrl.feedforward(0.5)
    assert b_f == 0.0 and k_f != 0.0


def test_p2_output_feedforward_realises_both_references():
    from planners import deadbeat_gain, p2_output_feedforward, split_feedforward

    left = S2SModel(LAT.A * DISTORTION, 0.8 * LAT.B, [0.01, 0.05], D=[0.1, 0.02], E=0.85, F=-0.02)
    right = S2SModel(LAT.A, LAT.B, [-0.01, -0.02], D=[-0.05, 0.01], E=0.9, F=0.01)
    K_left, K_right = deadbeat_gain(left.A, left.B), deadbeat_gain(right.A, right.B)
    r_left, r_right = -0.18, 0.42
    w_left, w_right = p2_output_feedforward(left, right, K_left, K_right, r_left, r_right)
    x = np.zeros(2)
    for _ in range(30):
        y_left = left.actual_step(x, K_left @ x + w_left)
        x = left.next_state(x, K_left @ x + w_left)
        y_right = right.actual_step(x, K_right @ x + w_right)
        x = right.next_state(x, K_right @ x + w_right)
    assert (y_left, y_right) == pytest.approx((r_left, r_right), abs=1e-9)
    k_f, b_f = split_feedforward(w_left, r_left)
    assert b_f == 0.0 and k_f * r_left == pytest.approx(w_left)


def test_lateral_output_tracking_with_under_stepping():
    """Lateral P2 on the leg-dependent truth with an actual-step map per leg: output
    tracking realises the commanded lateral velocity; state tracking does not."""
    truth = {Stance.LEFT: S2SModel(LAT.A * DISTORTION, 0.8 * LAT.B, D=[0.1, 0.02], E=0.85, F=-0.02),
             Stance.RIGHT: S2SModel(LAT.A, LAT.B, D=[0.05, 0.0], E=0.9, F=0.02)}
    v = np.full(240, 0.3)
    errors = {}
    for name in ("adaptive-state", "adaptive-output"):
        ctrl = controller(name, hlip=LAT, orbit="P2", step_width=0.3)
        _, y, _, _ = walk(ctrl, truth, v, LAT.p2_orbit(0.3, 0.3).x_left)
        errors[name] = p2_velocity_error(y, v, LAT.period)[-1]
    log.info("lateral under-stepping: %s", errors)
    assert abs(errors["adaptive-output"]) < 1e-4
    assert errors["adaptive-state"] == pytest.approx(-0.0116, abs=0.001)  # measured -0.0116


# --- constant force (drag) while stepping in place ------------------------------------------
def force_offset(hlip: HLIPModel, force: float, mass: float) -> np.ndarray:
    """C of a constant horizontal force on the H-LIP: p'' = lam^2 p + f in SSP, p'' = f in DSP."""
    f = force / mass
    a = f / hlip.lam**2  # = F z0 / (m g)
    dsp = np.array([0.5 * f * hlip.t_dsp**2 + a, f * hlip.t_dsp])
    return hlip.ssp_transition(hlip.t_ssp) @ dsp - np.array([a, 0.0])


def rk4_force_step(hlip, x, u, f, n=2000):
    """One H-LIP step with the constant acceleration ``f`` integrated by RK4."""

    def rk4(rhs, x, duration, n):
        h = duration / n
        for _ in range(n):
            k1 = rhs(x)
            k2 = rhs(x + 0.5 * h * k1)
            k3 = rhs(x + 0.5 * h * k2)
            k4 = rhs(x + h * k3)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return x

    x = np.asarray(x, float)
    if hlip.t_dsp:
        x = rk4(lambda s: np.array([s[1], f]), x, hlip.t_dsp, 50)
    x = x - np.array([u, 0.0])
    return rk4(lambda s: np.array([s[1], hlip.lam**2 * s[0] + f]), x, hlip.t_ssp, n)


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
def test_force_folds_into_c(t_dsp):
    hlip = HLIPModel(0.75, 0.3, t_dsp)
    C = force_offset(hlip, 100.0, 33.3)
    x, u = np.array([0.02, 0.3]), 0.1
    np.testing.assert_allclose(hlip.A @ x + hlip.B * u + C, rk4_force_step(hlip, x, u, 100.0 / 33.3), atol=1e-10)


def test_constant_force_stepping_in_place():
    """H-LIP truth plus a constant force F on a 33.3 kg model, v_d = 0."""
    v = np.zeros(150)
    hlip_err, adaptive_err = {}, {}
    for force in (25.0, 50.0, 100.0):
        truth = S2SModel(SAG.A, SAG.B, force_offset(SAG, force, 33.3))
        _, y, _, _ = walk(controller("hlip"), truth, v, np.zeros(2))
        hlip_err[force] = p1_velocity_error(y, v, SAG.period)[-1]
        _, y, _, _ = walk(controller("adaptive-state"), truth, v, np.zeros(2))
        adaptive_err[force] = p1_velocity_error(y, v, SAG.period)[-1]
    log.info("constant force, steady error: H-LIP %s, adaptive %s", hlip_err, adaptive_err)
    # method.md: about 0.99 m/s at 100 N (measured 0.993 with 33.3 kg; 1.002 with 33.0 kg)
    assert hlip_err[100.0] == pytest.approx(0.99, abs=0.01)
    assert hlip_err[25.0] == pytest.approx(hlip_err[100.0] / 4, rel=1e-9)  # linear in F
    assert hlip_err[50.0] == pytest.approx(hlip_err[100.0] / 2, rel=1e-9)
    assert max(abs(e) for e in adaptive_err.values()) < 1e-4


def test_ramped_force_adaptive_steps_in_place():
    """Force ramped 0 -> 100 N over 5 s (17 steps) as in E5; the adaptive controller settles."""
    ctrl = controller("adaptive-state")
    x = np.zeros(2)
    ys = []
    for k in range(120):
        force = 100.0 * min(k * SAG.period / 5.0, 1.0)
        truth = S2SModel(SAG.A, SAG.B, force_offset(SAG, force, 33.3))
        u = ctrl.step_size(x, "left", 0.0)
        ctrl.on_impact(x, u, u, "left")
        x = truth.next_state(x, u)
        ys.append(u)
    ys = np.array(ys)
    drift = ys[100:].sum() / (20 * SAG.period)  # distance travelled / time over the last 20 steps
    assert abs(drift) < 1e-3


# --- lateral P2 with leg-dependent truth ---------------------------------------------------
# method.md leaves the leg-dependent truth unspecified. Here: left-stance steps follow the
# section-5 distortion of the lateral H-LIP without the offset (A^H * M, 0.8 B^H, C = 0),
# right-stance steps the nominal H-LIP. H-LIP error at v_d = 0.3 (step width 0.3):
# -0.186 m/s (method.md: about -0.19). With C = [0.02, 0.1] on the left leg it would be
# -0.157 m/s, and at v_d = 0 the right step would fall below the 0.06 m limit.
LATERAL_TRUTH = {Stance.LEFT: S2SModel(LAT.A * DISTORTION, 0.8 * LAT.B), Stance.RIGHT: LAT.model}


@pytest.mark.parametrize("name, expected", [("hlip", -0.186), ("adaptive-state", 0.0), ("adaptive-output", 0.0)])
def test_lateral_p2_leg_dependent(name, expected):
    ctrl = controller(name, hlip=LAT, orbit="P2", step_width=0.3)
    v = np.full(160, 0.3)
    u, y, sts, _ = walk(ctrl, LATERAL_TRUTH, v, LAT.p2_orbit(0.3, 0.3).x_left)
    err = p2_velocity_error(y, v, LAT.period)
    log.info("lateral P2 %s: error %.4f, |err| < 0.005 from step %d", name, err[-1], last_violation(err, 0.005) + 1)
    assert err[-1] == pytest.approx(expected, abs=0.001)
    left = np.array([s is Stance.LEFT for s in sts])
    assert np.all(u[left] < 0) and np.all(u[~left] > 0)
    if name != "hlip":
        assert last_violation(err, 0.005) < 60  # measured 47 steps (about 24 per leg)
        left_est, right_est = ctrl.estimators
        # each model only learns from the steps taken from its own stance (80 + 79 = 159)
        assert (left_est.n_updates, right_est.n_updates) == (80, 79)
        assert np.abs(left_est.last_error).max() < 1e-5 and np.abs(right_est.last_error).max() < 1e-5
        assert not np.allclose(ctrl.model("left").A, ctrl.model("right").A)


# --- noise and outliers --------------------------------------------------------------------
@pytest.mark.parametrize("name", ["adaptive-state", "adaptive-output"])
def test_measurement_noise_long_run(name):
    rng = np.random.default_rng(7)
    n = 10_000
    v = np.full(n, 0.5)
    ctrl = controller(name)
    thetas = []

    def measure(k, x):
        if k % 100 == 0:
            thetas.append(np.concatenate([e.theta.ravel() for e in ctrl.estimators]))
        return x + rng.normal(0.0, 0.002, 2)

    _, y, _, _ = walk(ctrl, TOY, v, SAG.p1_orbit(0.5).x, measure=measure)
    err = p1_velocity_error(y, v, SAG.period)
    window_means = err[100:].reshape(-1, 100).mean(axis=1)
    log.info("%s with noise: mean error %.5f, worst 100-step mean %.4f, per-step std %.4f",
             name, err[100:].mean(), np.abs(window_means).max(), err[100:].std())
    assert np.abs(window_means).max() < 0.01
    thetas = np.array(thetas)
    assert np.all(np.isfinite(thetas)) and np.abs(thetas).max() < 10
    assert ctrl.n_refused == 0


def test_outlier_at_touchdown_does_not_destabilise():
    """A single touchdown measurement 10x the true state (e.g. an impact spike in the
    velocity estimate), on top of noise, with the error clipping safeguard configured.
    Control uses the (noisy) state; only learning sees the outlier."""
    results = {}
    for factor in (10.0, -10.0):
        rng = np.random.default_rng(3)
        ctrl = controller("adaptive-state", estimator=EstimatorConfig(error_clip=[0.02, 0.1]))
        v = np.full(1500, 0.5)
        _, y, _, _ = walk(ctrl, TOY, v, SAG.p1_orbit(0.5).x,
                          measure=lambda k, x: x + rng.normal(0.0, 0.002, 2),
                          learn_measure=lambda k, x, seen: factor * x if k == 1000 else seen)
        err = p1_velocity_error(y, v, SAG.period)
        results[factor] = (np.abs(err[1000:]).max(), np.abs(err[1100:].reshape(-1, 100).mean(axis=1)).max())
        assert ctrl.estimators[0].n_clipped >= 1
        assert np.all(np.isfinite(ctrl.estimators[0].theta))
    log.info("outlier 10x / -10x: worst step error after %s, worst 100-step mean after recovery %s",
             [round(r[0], 3) for r in results.values()], [round(r[1], 4) for r in results.values()])
    for worst, window in results.values():
        assert worst < 0.15  # measured 0.08 / 0.09
        assert window < 0.01


# --- 3-D composition -----------------------------------------------------------------------
@pytest.mark.parametrize("name", ["hlip", "adaptive-state", "adaptive-output"])
def test_stepping_3d_pair(name):
    stepper = Stepping3D(name, Stepping3DConfig(z0=0.75, t_ssp=0.3, step_width=0.3))
    T = 0.3
    sag_truth = TOY
    lat_truth = {Stance.LEFT: S2SModel(SAG.A * DISTORTION, 0.8 * SAG.B), Stance.RIGHT: SAG.model}
    xs, xl = np.zeros(2), SAG.p2_orbit(0.1, 0.3).x_left
    stance = Stance.LEFT
    ux_hist, uy_hist = [], []
    for _ in range(200):
        ux, uy = stepper.step_size(xs, xl, stance, (0.5, 0.1))
        stepper.on_impact(xs, xl, (ux, uy), None, stance)
        xs, xl = sag_truth.next_state(xs, ux), lat_truth[stance].next_state(xl, uy)
        ux_hist.append(ux), uy_hist.append(uy)
        stance = stance.other
    vx = ux_hist[-1] / T
    vy = (uy_hist[-1] + uy_hist[-2]) / (2 * T)
    if name == "hlip":
        assert abs(vx - 0.5) > 0.1  # the fixed model leaves an error on the toy plant
    else:
        assert vx == pytest.approx(0.5, abs=1e-3) and vy == pytest.approx(0.1, abs=1e-3)
    assert stepper.sagittal.config.orbit == "P1" and stepper.lateral.config.orbit == "P2"


def _lateral_in_place_with_early_impacts(t_impact, t_actual=0.35, steps=60, freeze=0.6):
    """Continuous LIP, lateral E1 gait (T = 0.4 s, z0 = 0.65 m), stepping in place, every
    impact at ``t_actual``; the step is planned each 1 ms on the pre-impact state predicted
    for ``t_impact`` and held after ``freeze`` of the step (as the walking controller does)."""
    ctrl = make_stepping_controller("hlip", SteppingConfig(LAT, orbit="P2", gain="lqr"))
    x, stance, dt, steps_taken = np.array([-0.06, 0.0]), Stance.LEFT, 1e-3, []
    flow = LAT.ssp_transition(dt)
    for _ in range(steps):
        t, u = 0.0, None
        while t < t_actual - 1e-9:
            if u is None or t < freeze * t_impact:
                u = ctrl.step_size(LAT.predict_pre_impact(x, t, t_impact), stance, 0.0)
            x, t = flow @ x, t + dt
        steps_taken.append(u)
        x, stance = x - [u, 0.0], stance.other
    return np.abs(steps_taken[-20:])


def test_early_impacts_need_the_measured_impact_time():
    """Why the walking controller predicts to the measured impact time: impacts 0.05 s early
    (the swing Bezier crosses the ground before its end) drive nominal-horizon H-LIP steps
    to the lateral limit; predicting to the actual impact keeps them near the 0.3 m width."""
    nominal = _lateral_in_place_with_early_impacts(t_impact=0.4)
    measured = _lateral_in_place_with_early_impacts(t_impact=0.35)
    log.info("lateral steps, nominal horizon: %.3f..%.3f; measured: %.3f..%.3f",
             nominal.min(), nominal.max(), measured.min(), measured.max())
    assert nominal.max() > 0.55  # saturating at 0.6
    assert measured.max() - measured.min() < 1e-3 and abs(measured.mean() - 0.3) < 0.05
