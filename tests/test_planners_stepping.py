"""The stepping-controller interface: factory, per-tick use, introspection, P2 bookkeeping."""

import logging

import numpy as np
import pytest

from planners import (
    CONTROLLER_NAMES,
    HLIPModel,
    S2SModel,
    Stance,
    SteppingConfig,
    SteppingController,
    make_stepping_controller,
)

SAG = HLIPModel(0.75, 0.3)
TOY = S2SModel(SAG.A * np.array([[1.2, 0.8], [1.2, 0.8]]), 0.8 * SAG.B, [0.02, 0.1])


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_factory_builds_each_controller(name):
    ctrl = make_stepping_controller(name, SteppingConfig(SAG))
    assert isinstance(ctrl, SteppingController) and ctrl.name == name
    # before any learning every controller is the H-LIP controller
    x = np.array([0.05, 0.45])
    orbit = SAG.p1_orbit(0.5)
    expected = orbit.u + SAG.deadbeat_gain() @ (x - orbit.x)
    assert ctrl.step_size(x, v_des=0.5) == pytest.approx(expected, abs=1e-12)
    np.testing.assert_allclose(ctrl.target(0.5), orbit.x, atol=1e-12)
    np.testing.assert_allclose(ctrl.last_target, orbit.x, atol=1e-12)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_step_size_every_tick_with_predicted_state(name):
    """Within a step of the (H-LIP) plant the predicted pre-impact state is constant, so the
    step command computed every tick is constant too, and calling it has no side effects."""
    ctrl = make_stepping_controller(name, SteppingConfig(SAG))
    x_plus = np.array([-0.07, 0.5])
    commands = []
    for t in np.linspace(0.0, SAG.t_ssp, 301):
        x_t = SAG.ssp_transition(t) @ x_plus
        commands.append(ctrl.step_size(SAG.predict_pre_impact(x_t, t), "left", 0.5))
    assert np.ptp(commands) < 1e-12
    assert ctrl.n_updates == 0 and ctrl.last_prediction_error is None


@pytest.mark.parametrize("name", ["adaptive-state", "adaptive-output"])
def test_lqr_gain_variant_converges(name):
    ctrl = make_stepping_controller(name, SteppingConfig(SAG, gain="lqr"))
    x = np.zeros(2)
    for _ in range(200):
        u = ctrl.step_size(x, v_des=0.5)
        ctrl.on_impact(x, u)
        x = TOY.next_state(x, u)
    assert u / SAG.period == pytest.approx(0.5, abs=1e-4)
    A, B, K = ctrl.model().A, ctrl.model().B, ctrl.gain()
    assert max(abs(np.linalg.eigvals(A + np.outer(B, K)))) > 1e-3  # not deadbeat


def test_introspection_after_learning():
    ctrl = make_stepping_controller("adaptive-output", SteppingConfig(SAG))
    truth = S2SModel(TOY.A, TOY.B, TOY.C, D=[0.1, 0.02], E=0.85, F=-0.02)
    x = np.zeros(2)
    for _ in range(100):
        u = ctrl.step_size(x, v_des=0.5)
        y = truth.actual_step(x, u)
        ctrl.on_impact(x, u, y)
        x = truth.next_state(x, y)
    model = ctrl.model()
    assert model.theta(with_output=True).shape == (4, 3)
    assert ctrl.last_prediction_error.shape == (3,)
    assert ctrl.n_updates == 99 and ctrl.n_refused == 0
    plan = ctrl.plan(0.5)
    assert plan.u_ref == pytest.approx(0.15)
    # the target is the closed-loop equilibrium of the learned model, realised by the plant
    np.testing.assert_allclose(plan.x_target, x, atol=1e-6)
    k_f, b_f = ctrl.feedforward(0.5)
    assert ctrl.step_size(x, v_des=0.5) == pytest.approx(ctrl.gain() @ x + k_f * 0.15 + b_f)
    ctrl.reset()
    assert ctrl.n_updates == 0 and ctrl.model() is SAG.model


def test_p2_requires_stance_and_uses_its_side():
    lat = HLIPModel(0.65, 0.4)
    ctrl = make_stepping_controller("hlip", SteppingConfig(lat, orbit="P2", step_width=0.3))
    with pytest.raises(ValueError, match="stance is required"):
        ctrl.step_size(np.zeros(2), v_des=0.0)
    orbit = lat.p2_orbit(0.2, 0.3)
    assert ctrl.step_size(orbit.x_left, "left", 0.2) == pytest.approx(orbit.u_left)
    assert ctrl.step_size(orbit.x_right, Stance.RIGHT, 0.2) == pytest.approx(orbit.u_right)
    np.testing.assert_allclose(ctrl.target(0.2, "right"), orbit.x_right, atol=1e-12)


def test_p2_non_alternating_touchdown_is_not_learned(caplog):
    lat = HLIPModel(0.65, 0.4)
    ctrl = make_stepping_controller("adaptive-state", SteppingConfig(lat, orbit="P2"))
    orbit = lat.p2_orbit(0.0, 0.3)
    ctrl.on_impact(orbit.x_left, orbit.u_left, None, "left")
    with caplog.at_level(logging.WARNING, logger="planners.stepping"):
        ctrl.on_impact(orbit.x_left, orbit.u_left, None, "left")
    assert "did not alternate" in caplog.text
    assert sum(e.n_samples for e in ctrl.estimators) == 0
    ctrl.on_impact(orbit.x_right, orbit.u_right, None, "right")
    left, right = ctrl.estimators
    assert (left.n_samples, right.n_samples) == (1, 0)  # the left model learns the left step


def test_step_limits_applied_and_optional():
    ctrl = make_stepping_controller("hlip", SteppingConfig(SAG))
    assert ctrl.step_size(np.array([0.0, 5.0]), v_des=0.0) == 1.0
    free = make_stepping_controller("hlip", SteppingConfig(SAG, limits=None))
    assert free.step_size(np.array([0.0, 5.0]), v_des=0.0) > 1.0


def test_lqr_gain_2x2_matches_scipy_riccati():
    """The float doubling iteration of the stepping controllers' LQR gain gives scipy's gain
    (``planners.lqr_gain``, solve_discrete_are) on H-LIP pairs and on random pairs."""
    from planners import lqr_gain
    from planners.stepping import lqr_gain_2x2

    rng = np.random.default_rng(3)
    pairs = [(SAG.A, SAG.B), (TOY.A, TOY.B), (HLIPModel(0.75, 0.4).A, HLIPModel(0.75, 0.4).B)]
    pairs += [(rng.normal(size=(2, 2)) * rng.uniform(0.2, 3.0), rng.normal(size=2)) for _ in range(300)]
    for A, B in pairs:
        M = rng.normal(size=(2, 2))
        for Q, R in ((np.eye(2), 10.0), (M @ M.T + 0.01 * np.eye(2), float(rng.uniform(0.1, 20.0)))):
            K_ref = lqr_gain(A, B, Q, R)
            np.testing.assert_allclose(lqr_gain_2x2(A, B, Q, R), K_ref, rtol=1e-8, atol=1e-8 * (1 + abs(K_ref).max()))


def test_small_qp_matches_a_brute_force_search():
    from planners import small_qp

    rng = np.random.default_rng(3)
    for _ in range(20):
        M = rng.standard_normal((3, 3))
        H = M @ M.T + 0.5 * np.eye(3)
        g = rng.standard_normal(3)
        G = np.vstack([np.eye(3), -np.eye(3), rng.standard_normal((2, 3))])
        h = np.concatenate([np.full(3, 0.5), np.full(3, 0.5), rng.uniform(0.0, 0.5, 2)])
        u, violation = small_qp(H, g, G, h)
        assert violation < 1e-7
        grid = np.stack(np.meshgrid(*[np.linspace(-0.5, 0.5, 41)] * 3), -1).reshape(-1, 3)
        ok = grid[np.all(grid @ G.T <= h + 1e-12, axis=1)]
        cost = lambda x: 0.5 * np.einsum("...i,ij,...j", x, H, x) + x @ g
        assert cost(u) <= cost(ok).min() + 1e-9
    # rows that admit no point: the violation says so
    _, violation = small_qp(np.eye(1), np.zeros(1), np.array([[1.0], [-1.0]]), np.array([-1.0, -1.0]))
    assert violation > 0.1


def test_horizon_plan_keeps_the_limits_and_the_crossover_row():
    from planners import HorizonPlanner, StepLimits

    hlip = HLIPModel(0.75, 0.3)
    ctrl = make_stepping_controller("hlip", SteppingConfig(hlip, orbit="P2", step_width=0.3))
    plans = [ctrl.plan(0.0, Stance.LEFT), ctrl.plan(0.0, Stance.RIGHT)]
    u_orbit = [p.u_ref for p in plans]
    models = [hlip.model, hlip.model]
    limits = StepLimits(lateral_min=0.06, lateral_max=0.6)
    planner = HorizonPlanner(hlip, 3, crossover_margin=0.04)
    free = HorizonPlanner(hlip, 3, crossover_margin=None)
    line = plans[0].x_target[0]
    # left stance, the COM moving right fast: the one-step step lands far right (beyond 0.6 m)
    x = np.array([-0.3, -1.2])
    assert ctrl._command(0, x, plans[0]) < -0.6
    u = planner.plan(x, Stance.LEFT, 0, models, plans, u_orbit, limits, True)
    assert -0.6 - 1e-9 <= u <= -0.06 + 1e-9 and planner.clears(u, Stance.LEFT, line, u_orbit[0])
    # the COM moving left over the stance foot: the one-step step crosses under the COM line,
    # the row keeps the right foot 4 cm right of it
    x = np.array([-0.05, 0.3])
    u_one = ctrl._command(0, x, plans[0])
    assert not planner.clears(u_one, Stance.LEFT, line, u_orbit[0])
    u = planner.plan(x, Stance.LEFT, 0, models, plans, u_orbit, limits, True)
    assert u == pytest.approx(line - 0.04, abs=1e-9) and planner.clears(u, Stance.LEFT, line, u_orbit[0])
    u_free = free.plan(x, Stance.LEFT, 0, models, plans, u_orbit, limits, True)
    assert u_free > u + 0.01 and -0.6 <= u_free <= -0.06 + 1e-9
    with pytest.raises(ValueError, match="steps must be an integer in \\[2, 6\\], got 1"):
        HorizonPlanner(hlip, 1)


@pytest.mark.parametrize("name", ["adaptive-state", "adaptive-output"])
@pytest.mark.parametrize("orbit", ["P1", "P2"])
def test_pivot_shift_is_the_force_the_offset_learned(name, orbit):
    """On a plant that is H-LIP under a steady force (a pivot moved by d: C = (A_H - I) [d, 0]),
    the pivot shift of each step approaches d (each stance of P2, whose in-place steps do not
    identify A, B and C apart); H-LIP's is 0."""
    d = 0.115  # 50 N on 33.3 kg at z0 = 0.75 m
    truth = S2SModel(SAG.A, SAG.B, (SAG.A - np.eye(2)) @ np.array([d, 0.0]))
    ctrl = make_stepping_controller(name, SteppingConfig(SAG, orbit=orbit))
    assert ctrl.pivot_shift() == 0.0
    x, stance = ctrl.target(0.0, "left").copy(), Stance.LEFT
    for _ in range(300):
        u = ctrl.step_size(x, stance)
        ctrl.on_impact(x, u, stance=stance)
        x, stance = truth.next_state(x, u), stance.other
    shifts = []
    for _ in range(2):  # a step from each stance (P2: each leg's model)
        u = ctrl.step_size(x, stance)
        ctrl.on_impact(x, u, stance=stance)
        shifts.append(ctrl.pivot_shift())
        x, stance = truth.next_state(x, u), stance.other
    assert shifts == pytest.approx([d, d], abs=0.005)
    hlip = make_stepping_controller("hlip", SteppingConfig(SAG, orbit=orbit))
    hlip.on_impact(x, 0.1, stance="left")
    hlip.on_impact(x, -0.1, stance="right")
    assert hlip.pivot_shift() == 0.0


def test_p2_pivot_shift_is_what_both_legs_share():
    """P2 with leg-dependent truths whose offsets are pivot shifts of +0.08 and -0.04 m: the
    shift of every step is their mean, 0.02 m (a force moves both pivots alike; the rest is the
    orbit's leg asymmetry, which the per-leg models keep)."""
    truths = {Stance.LEFT: S2SModel(SAG.A, SAG.B, (SAG.A - np.eye(2)) @ np.array([0.08, 0.0])),
              Stance.RIGHT: S2SModel(SAG.A, SAG.B, (SAG.A - np.eye(2)) @ np.array([-0.04, 0.0]))}
    ctrl = make_stepping_controller("adaptive-state", SteppingConfig(SAG, orbit="P2"))
    x, stance = ctrl.target(0.0, "left").copy(), Stance.LEFT
    shifts = []
    for _ in range(400):
        u = ctrl.step_size(x, stance)
        ctrl.on_impact(x, u, stance=stance)
        shifts.append(ctrl.pivot_shift())
        x, stance = truths[stance].next_state(x, u), stance.other
    assert shifts[-2:] == pytest.approx([0.02, 0.02], abs=0.005)
