"""The QP's relaxation (wbc.qp, wbc.relaxation): when ProxQP cannot solve the QP, a relaxed
problem with slack on the loop and stance-contact rows gives torques within their limits that
satisfy the dynamics, and a diagnostic names the rows that gave and bound.

Hand-made QPs first, then Cassie's QP made infeasible on purpose, then the scripts.
"""

import json
import logging
import os

import numpy as np
import pytest

from example_runs import run_example, run_in_process, run_script
from wbc import WholeBodyController
from wbc.relaxation import QPDiagnostics, RelaxationSettings, binding_rows, relaxed_problem, velocity_names
from wbc.solvers import ProxQPSolver, SolverSettings


def solve(H, g, A, b, C, l, u):
    solver = ProxQPSolver(SolverSettings(eps_abs=1e-9, max_iter=1000))
    x, ok = solver.solve(H, g, A, b, C, l, u)
    return np.array(x), ok, solver.status


# ---------------------------------------------------------------- small hand-made QPs
# y = (y0, y1): y0 = 1 (may give), y0 + y1 = 0 (hard), -0.5 <= y1 <= 0.5: infeasible as it is
H = 1e-6 * np.eye(2)
g = np.zeros(2)
A = np.array([[1.0, 0.0], [1.0, 1.0]])
b = np.array([1.0, 0.0])
C = np.array([[0.0, 1.0]])
lo, hi = np.array([-0.5]), np.array([0.5])


def test_small_infeasible_qp_is_infeasible_and_its_relaxation_gives_on_the_soft_row_only():
    _, ok, status = solve(H, g, A, b, C, lo, hi)
    assert not ok and "INFEASIBLE" in status
    prob = relaxed_problem(H, g, A, b, C, lo, hi, np.array([0]), 1e4)
    assert prob[0].shape == (3, 3) and prob[2].shape == (2, 3) and prob[4].shape == (1, 3)
    x, ok, status = solve(*prob)
    assert ok, status
    y0, y1, s = x
    assert y1 == pytest.approx(-0.5, abs=1e-6)            # the hard inequality binds
    assert y0 + y1 == pytest.approx(0.0, abs=1e-6)        # the hard equality holds
    assert y0 - s == pytest.approx(1.0, abs=1e-6)         # the soft row gave by s
    assert s == pytest.approx(-0.5, abs=1e-5)
    assert binding_rows(C, lo, hi, x[:2], ["torque limit j"], 0, 0, 1e-5) == ["torque limit j"]


def test_relaxation_of_a_feasible_qp_moves_it_by_order_1_over_the_slack_weight():
    # feasible, with a cost that pulls y0 off its row: the relaxed solution is the nominal one
    # up to a slack ~ 1 / w_s (which is why the nominal problem is solved as it is, first)
    Hc, gc, b_ok = np.eye(2), np.array([-10.0, 0.0]), np.array([0.25, 0.0])
    x_nom, ok, _ = solve(Hc, gc, A, b_ok, C, lo, hi)
    assert ok
    slacks = []
    for w in (1e2, 1e4, 1e6):
        x, ok, _ = solve(*relaxed_problem(Hc, gc, A, b_ok, C, lo, hi, np.array([0]), w))
        assert ok
        assert np.abs(x[:2] - x_nom).max() < 20.0 / w
        slacks.append(abs(x[2]))
    assert slacks[0] > slacks[1] > slacks[2] > 0
    assert slacks[2] < 1e-4


def test_binding_rows_names_normal_force_bounds_and_skips_free_and_fixed_rows():
    # rows: friction (y0 <= 0), normal -f_max <= y1 <= -f_min, torque fixed at 0 (l = u), torque free
    Cb = np.eye(4)
    lb = np.array([-1e9, -100.0, 0.0, -5.0])
    ub = np.array([0.0, -10.0, 0.0, 5.0])
    names = ["friction p +x", "normal force p", "torque limit a", "torque limit b"]
    y = np.array([0.0, -10.0, 0.0, 1.0])
    assert binding_rows(Cb, lb, ub, y, names, 1, 1, 1e-6) == ["friction p +x", "minimum normal force p"]
    y = np.array([-1.0, -100.0, 0.0, -5.0])
    assert binding_rows(Cb, lb, ub, y, names, 1, 1, 1e-6) == ["maximum normal force p", "torque limit b"]


def test_diagnostics_count_rows_and_log_at_a_limited_rate(caplog):
    d = QPDiagnostics(RelaxationSettings(log_every=100, keep_events=3))
    with caplog.at_level(logging.WARNING, logger="wbc.qp"):
        for k in range(10):
            d.record({"solve": k + 1, "kind": "relaxed", "status": "PROXQP_PRIMAL_INFEASIBLE",
                      "gave": [["stance contact left-toe z", 0.5]], "bind": ["torque limit left-knee-op"]})
        d.record({"solve": 200, "kind": "failed", "status": "PROXQP_MAX_ITER_REACHED", "conflict": ["dynamics base z"]})
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2  # the first event, and the next one 100 solves later
    assert "stance contact left-toe z" in lines[0] and "torque limit left-knee-op" in lines[0]
    assert "9 more events" in lines[1] and "dynamics base z" in lines[1]
    s = d.summary()
    assert (s["relaxed"], s["failed"], s["first_solve"], s["last_solve"]) == (10, 1, 1, 200)
    assert s["rows"]["torque limit left-knee-op"] == 10
    full = d.to_dict()
    assert len(full["events"]) == 3 and full["events_dropped"] == 8


def test_settings_refuse_bad_values():
    for kw in ({"slack_weight": 0.0}, {"slack_weight": float("nan")}, {"retry_weight": -1.0}, {"log_every": 0},
               {"gave_tol": -1.0}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            RelaxationSettings(**kw)


# ---------------------------------------------------------------- Cassie's QP
@pytest.fixture
def standing(cassie):
    ctrl = WholeBodyController(cassie)
    q0 = ctrl.equilibrium_configuration(cassie.q_stand)
    ctrl.reset_references(q0)
    return ctrl, q0


def test_row_names_say_what_each_row_is(cassie, standing):
    ctrl, q0 = standing
    ctrl.set_stance({"left"})
    eq, ineq, relax = ctrl.qp.row_names(ctrl.cache)
    qp = ctrl.qp
    assert len(eq) == qp.nr_eq and len(ineq) == qp.nr_in
    assert len(set(eq)) == len(eq) and len(set(ineq)) == len(ineq)
    for name in ("stance contact left-toe z", "stance contact left-heel y", "swing force right-toe x",
                 "loop left-pitch-rod-joint 0", "dynamics base z"):
        assert name in eq, name
    for name in ("friction right-heel +y", "normal force left-toe", "torque limit left-knee-op"):
        assert name in ineq, name
    assert [eq[i] for i in relax] == [f"stance contact {n}" for n in
                                      ("left-toe x", "left-toe y", "left-toe z", "left-heel y", "left-heel z")]
    qp.relaxation.relax_loops = True  # the loop rows as well
    eq, ineq, relax = ctrl.qp.row_names(ctrl.cache)
    assert len(relax) == qp.n_l + 5
    assert all(eq[i].startswith(("loop ", "stance contact left")) for i in relax)
    assert velocity_names(cassie.model)[:6] == ["base x", "base y", "base z", "base rx", "base ry", "base rz"]


def test_impossible_torque_limits_give_relaxed_torques_within_limits_that_satisfy_the_dynamics(cassie, standing):
    """Torque limits of 0.1 N m while standing: no torques hold the feet still (the QP is
    infeasible); the relaxed problem's torques are finite, within the limits, and the torque
    rows are named. (1 N m limits are still feasible for one tick at rest: the robot can
    accelerate downwards with its feet still; in the closed loop see the stand.py test.)"""
    ctrl, q0 = standing
    qp = ctrl.qp
    v = np.zeros(cassie.model.nv)
    assert ctrl.compute(q0, v).solved and not qp.relaxed
    qp.set_torque_limit(np.full(cassie.nu, 0.1))
    failures = qp.failures
    res = ctrl.compute(q0, v)
    assert res.solved and res.relaxed and res.status.startswith("RELAXED (PROXQP_PRIMAL_INFEASIBLE")
    assert qp.failures == failures and qp.relaxed == 1
    assert np.all(np.isfinite(res.tau)) and np.all(np.abs(res.tau) <= 0.1 + 1e-12)
    event = qp.diagnostics.events[-1]
    assert event["kind"] == "relaxed"
    torque_rows = [n for n in event["bind"] if n.startswith("torque limit ")]
    assert len(torque_rows) >= 5, event["bind"]
    assert all(n[len("torque limit "):] in cassie.actuated_joints for n in torque_rows)
    assert event["gave"] and all(n.startswith("stance contact ") for n, _ in event["gave"])
    assert event["slack_weight"] == qp.relaxation.slack_weight
    # the result obeys the dynamics with its own accelerations and forces (torques hard, kinematics gave)
    cache = ctrl.cache
    rhs = np.zeros(qp.nv)
    rhs[qp.actuated_v] = res.tau
    for c in qp.constraints:
        rhs += c.compute_jacobian(cache).T @ res.constraint_forces[c.name]
    for c in qp.contacts:
        for name, force in zip([c.front, c.back], res.contact_forces[c.name]):
            rhs += cache.jacobian(cache.frame_id(name))[:3].T @ force
    assert np.abs(cache.M @ res.vdot + cache.h + qp.damping * v - rhs).max() < 1e-6
    for c in qp.constraints:  # the loops (and locked springs) hold: only the feet gave
        J = c.compute_jacobian(cache)
        err = J @ res.vdot + c.compute_drift(cache) - c.desired_acceleration(cache, J)
        assert np.abs(err).max() < 1e-6, c.name
    for c in qp.contacts:  # unilateral and inside the pyramid, still
        mu = c.mu / np.sqrt(2.0)
        for D, F in zip(c.directions(), res.contact_forces[c.name]):
            f = D @ F
            assert np.all(np.abs(f[:-1]) <= mu * f[-1] + 1e-6) and f[-1] >= -1e-9
    # the relaxed problem is the docstring's relaxed QP (reference_problem(relaxed=True)), reduced
    (H2, g2, A2, b2, C2, l2, u2), y2 = qp.last_relaxed
    ref = qp.reference_problem(cache, relaxed=True)
    solver = ProxQPSolver(SolverSettings(eps_abs=1e-10, max_iter=10000))
    x_full, ok = solver.solve(*ref)
    assert ok, solver.status
    y_exact, ok = ProxQPSolver(SolverSettings(eps_abs=1e-10, max_iter=10000)).solve(H2, g2, A2, b2, C2, l2, u2)
    assert ok
    x_red = qp.expand(np.array(y_exact[:qp.nr]), cache)
    np.testing.assert_allclose(x_red[qp.i_tau], x_full[qp.i_tau], atol=1e-4)
    np.testing.assert_allclose(x_red[:qp.nv], x_full[:qp.nv], atol=1e-4)
    np.testing.assert_allclose(y_exact[qp.nr:], x_full[qp.n:], atol=1e-5)                  # the slacks, row by row
    np.testing.assert_allclose(res.tau, x_full[qp.i_tau], atol=1e-3)   # the tick's own relaxed solve
    # and with the limits back, the nominal QP solves again
    qp.set_torque_limit(cassie.torque_limit)
    res = ctrl.compute(q0, v)
    assert res.solved and not res.relaxed and qp.relaxed == 1


def test_the_loop_slack_variant_matches_its_reference_problem_too(cassie, standing):
    ctrl, q0 = standing
    qp = ctrl.qp
    qp.relaxation.relax_loops = True
    v = np.zeros(cassie.model.nv)
    ctrl.compute(q0, v)
    qp.set_torque_limit(np.full(cassie.nu, 0.1))
    res = ctrl.compute(q0, v)
    assert res.relaxed and np.all(np.abs(res.tau) <= 0.1 + 1e-12)
    (H2, g2, A2, b2, C2, l2, u2), _ = qp.last_relaxed
    assert H2.shape[0] == qp.nr + qp.n_l + qp.n_c  # both feet in stance: every contact row
    x_full, ok = ProxQPSolver(SolverSettings(eps_abs=1e-10, max_iter=10000)).solve(
        *qp.reference_problem(ctrl.cache, relaxed=True))
    assert ok
    y_exact, ok = ProxQPSolver(SolverSettings(eps_abs=1e-10, max_iter=10000)).solve(H2, g2, A2, b2, C2, l2, u2)
    assert ok
    np.testing.assert_allclose(qp.expand(np.array(y_exact[:qp.nr]), ctrl.cache)[qp.i_tau], x_full[qp.i_tau], atol=1e-4)
    np.testing.assert_allclose(y_exact[qp.nr:], x_full[qp.n:], atol=1e-5)


def test_a_failed_relaxed_solve_is_retried_at_the_retry_weight(cassie, standing):
    ctrl, q0 = standing
    qp = ctrl.qp
    v = np.zeros(cassie.model.nv)
    ctrl.compute(q0, v)
    qp.set_torque_limit(np.full(cassie.nu, 0.1))
    qp.relaxation.slack_weight = 1e30  # beyond what the solver can take
    res = ctrl.compute(q0, v)
    assert res.relaxed and qp.failures == 0
    assert qp.diagnostics.events[-1]["slack_weight"] == qp.relaxation.retry_weight


def test_a_failed_relaxed_solve_still_falls_back_and_names_the_conflict(cassie, standing):
    ctrl, q0 = standing
    qp = ctrl.qp
    v = np.zeros(cassie.model.nv)
    ctrl.compute(q0, v)
    qp.set_torque_limit(np.full(cassie.nu, 0.1))
    qp.relax_solver.settings.max_iter = 1  # the relaxed solve cannot finish
    res = ctrl.compute(q0, v)
    assert not res.solved and not res.relaxed and qp.failures == 1 and qp.relaxed == 0
    assert np.all(np.isfinite(res.tau))
    event = qp.diagnostics.events[-1]
    assert event["kind"] == "failed" and event["relaxed_status"] == "PROXQP_MAX_ITER_REACHED"
    assert event["conflict"] and all(isinstance(n, str) for n in event["conflict"])


# ---------------------------------------------------------------- the scripts
def test_stand_with_1_percent_torque_limits_is_relaxed_never_failed(tmp_path):
    out = tmp_path / "stand"
    s = run_example("stand", out, "--torque-limit-scale", "0.01", "--duration", "0.5")
    assert s["qp_failures"] == 0 and s["qp_relaxed"] > 0, (s["qp_failures"], s["qp_relaxed"])
    assert s["qp_solved_fraction"] == 1.0
    with open(os.path.join(out, "qp_diagnostics.json")) as fh:
        record = json.load(fh)
    assert record["summary"]["relaxed"] == s["qp_relaxed"]
    assert any(n.startswith("torque limit ") for n in s["qp_diagnostics"]["rows"])
    assert record["events"][0]["t_s"] >= 0.0


def test_stand_refuses_a_bad_torque_limit_scale():
    for bad in ("0", "-1", "1.5", "nan", "x"):  # (the first in a child process, the others in this one)
        res = (run_script if bad == "0" else run_in_process)("stand", "--torque-limit-scale", bad)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, (bad, res.stderr)
        assert "--torque-limit-scale" in res.stderr


@pytest.mark.slow
def test_100N_drag_walk_has_no_solver_failures(tmp_path):
    """walk.py --drag 100:0 --profile 0:0:30 (MuJoCo, adaptive-state): 0 solver failures over the
    run (it may fall: that is the disturbances issue; then the run ends at the fall)."""
    out = tmp_path / "drag"
    s = run_example("walk", out, "--drag", "100:0", "--profile", "0:0:30", timeout=3600)
    assert s["qp_failures"] == 0
    assert s["qp_diagnostics"]["relaxed"] == s["qp_relaxed"]
    assert s["fell"] or s["sim_time_s"] >= 30.0 - 1e-6
    assert os.path.isfile(os.path.join(out, "qp_diagnostics.json"))


@pytest.mark.parametrize("name", ["g1", "go2", "bolt"])
def test_row_names_of_flat_and_point_feet(name):
    import robots

    robot = robots.load(name)
    ctrl = WholeBodyController(robot)
    ctrl.cache.update(robot.q_stand, np.zeros(robot.model.nv))
    eq, ineq, relax = ctrl.qp.row_names(ctrl.cache)
    assert len(eq) == ctrl.qp.nr_eq and len(ineq) == ctrl.qp.nr_in
    assert len(set(eq)) == len(eq) and len(set(ineq)) == len(ineq)
    assert len(relax) == ctrl.qp.n_c  # every foot in stance: all its rows may give
    assert all(n.startswith("stance contact ") for n in (eq[i] for i in relax))
    assert sum(n.startswith("torque limit ") for n in ineq) == robot.nu
