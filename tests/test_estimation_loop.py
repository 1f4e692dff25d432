"""The estimators on an engine's sensors (a short real run) and the loop's error figures."""

from __future__ import annotations

import numpy as np
import pytest

import backends
import robots
from estimation import RobotEstimator
from harness.estimation_loop import ESTIMATORS, EstimatingBackend, estimation_summary, wrap
from robots.spatial import base_roll_pitch, quat_to_matrix, so3_exp


@pytest.fixture(scope="module")
def cassie():
    return robots.load("cassie")


@pytest.mark.parametrize("method", ["inekf", "kf"])
def test_filter_converges_on_a_standing_cassie_mujoco(cassie, method):
    """Standing QP on MuJoCo, the filter started 0.2 m/s and 2 deg of roll off the truth: after
    1.5 s the velocity error is below 0.03 m/s and the roll error below 0.5 deg (InEKF) / 1 deg
    (baseline), the height within 1 cm."""
    from walking import StandingController

    with backends.make("mujoco", cassie) as sim:
        ctrl = StandingController(cassie)
        q0 = ctrl.equilibrium_configuration(cassie.q_stand)
        sim.reset(q0)
        ctrl.start(q0)
        sim.enable_sensors(seed=2)
        est = RobotEstimator(cassie, method)
        q_start = q0.copy()
        rot = so3_exp(np.array([np.radians(2.0), 0.0, 0.0])) @ quat_to_matrix(q0[3:7])
        from robots.spatial import matrix_to_quat_wxyz

        w, x, y, z = matrix_to_quat_wxyz(rot)
        q_start[3:7] = (x, y, z, w)
        v_start = np.zeros(cassie.model.nv)
        v_start[0] = 0.2
        est.reset(q_start, v_start, sim.sensors())
        for _ in range(1500):
            s = sim.state()
            sim.step(ctrl.update(s.t, s.q, s.v, None, (0.0, 0.0, 0.0)).tau)
            q, v = est.update(sim.sensors())
        truth = sim.state()
    r_t = quat_to_matrix(truth.q[3:7])
    r_e = quat_to_matrix(q[3:7])
    v_err = np.linalg.norm(r_e @ v[:3] - r_t @ truth.v[:3])
    roll_err = np.degrees(abs(base_roll_pitch(q)[0] - base_roll_pitch(truth.q)[0]))
    assert v_err < 0.03, v_err
    assert roll_err < (0.5 if method == "inekf" else 1.0), roll_err
    assert abs(q[2] - truth.q[2]) < 0.01


def test_wrapped_backend_reports_the_estimate_and_true_passes_through(cassie):
    with backends.make("mujoco", cassie) as sim:
        sim.reset()
        assert wrap(sim, cassie, "true") is sim
        est = wrap(sim, cassie, "inekf", seed=3)
        assert isinstance(est, EstimatingBackend) and est.nu == sim.nu  # attributes pass through
        sim.step(np.zeros(sim.nu))
        a, b = est.measured_state(), est.measured_state()  # one update per tick
        assert a.t == b.t == sim.time and np.array_equal(a.q, b.q)
        assert len(est.update_s) == 1
        assert not np.array_equal(a.q[7:], sim.state().q[7:])  # encoders, not the truth
        with pytest.raises(ValueError, match="estimator must be one of"):
            EstimatingBackend(sim, cassie, "magic")
    assert ESTIMATORS == ("true", "kf", "inekf")


def test_estimation_summary_figures():
    """Known errors in, the figures out: 0.03 m/s lateral, 2 cm height, 1 deg roll, yaw drifting
    6 deg over a minute, 0.5 m position error after 10 m walked."""
    n = 601
    t = np.linspace(0.0, 60.0, n)
    nq, nv = 8, 7
    qt = np.zeros((n, nq))
    qt[:, 0] = np.linspace(0.0, 10.0, n)
    qt[:, 2] = 0.9
    qt[:, 6] = 1.0
    vt = np.zeros((n, nv))
    vt[:, 0] = 10.0 / 60.0
    qe, ve = qt.copy(), vt.copy()
    ve[:, 1] += 0.03
    qe[:, 2] += 0.02
    qe[:, 0] += np.linspace(0.0, 0.5, n)
    roll, yaw = np.radians(1.0), np.radians(np.linspace(0.0, 6.0, n))
    # q = Rz(yaw) Rx(roll) as x y z w
    qe[:, 3] = np.sin(roll / 2) * np.cos(yaw / 2)
    qe[:, 4] = np.sin(roll / 2) * np.sin(yaw / 2)
    qe[:, 5] = np.cos(roll / 2) * np.sin(yaw / 2)
    qe[:, 6] = np.cos(roll / 2) * np.cos(yaw / 2)
    # the estimated body velocity in the estimated frame: keep the world velocity error (0, 0.03)
    for k in range(n):
        ve[k, :3] = quat_to_matrix(qe[k, 3:7]).T @ np.array([vt[k, 0], 0.03, 0.0])
    s = estimation_summary({"t": t, "estimate_q": qe, "estimate_v": ve, "estimate_true_q": qt,
                            "estimate_true_v": vt})
    assert s["velocity_rms_m_per_s"] == pytest.approx(0.03, rel=1e-6)
    assert s["velocity_rms_xy_m_per_s"][0] == pytest.approx(0.0, abs=1e-9)
    assert s["height_rms_m"] == pytest.approx(0.02)
    assert s["roll_rms_deg"] == pytest.approx(1.0, rel=1e-3)
    assert s["pitch_rms_deg"] == pytest.approx(0.0, abs=1e-6)
    assert s["yaw_drift_deg_per_min"] == pytest.approx(6.0, rel=1e-6)
    assert s["position_drift_per_m"] == pytest.approx(0.05, rel=1e-6)
    assert estimation_summary({"t": t}) is None


def test_leg_kinematics_on_the_reduced_model_match_the_full_model(cassie):
    """The legs-only model (other joints and the base locked) gives the full model's sole frames."""
    import pinocchio as pin

    est = RobotEstimator(cassie, "inekf")
    model, data = cassie.model, cassie.model.createData()
    rng = np.random.default_rng(4)
    for i in range(20):
        q = cassie.q_stand.copy()
        q[:7] = pin.neutral(model)[:7]
        q[7:] += rng.normal(0.0, 0.3, q.size - 7) * (i > 0)
        pin.forwardKinematics(model, data, q)
        full = np.array([pin.updateFramePlacement(model, data, model.getFrameId(f"{f}-sole")).translation
                         for f in est.feet]) - est.r
        assert np.allclose(est.leg_kinematics(q[7:]), full, atol=1e-12, rtol=0.0)


@pytest.mark.skipif(not __import__("estimation").kernels.AVAILABLE, reason="numba not installed")
def test_robot_estimator_compiled_matches_numpy(cassie):
    """RobotEstimator's output with the compiled tick against the numpy methods over 2 s of readings
    (noisy IMU and encoders, a foot lifting every 0.4 s): the same (q, v) within 1e-9."""
    from backends.sensors import SensorReading

    rng = np.random.default_rng(9)
    k, nq, nv = len(cassie.feet), cassie.model.nq, cassie.model.nv
    fast, ref = (RobotEstimator(cassie, "inekf", compiled=c) for c in (True, False))
    q0 = cassie.q_stand
    readings = []
    for i in range(2000):
        t = i * 1e-3
        contact = np.ones(k, dtype=bool)
        if (t // 0.4) % 2:
            contact[i // 400 % k] = False
        readings.append(SensorReading(t, q0[7:] + rng.normal(0, 1e-3, nq - 7), rng.normal(0, 0.01, nv - 6),
                                      rng.normal(0, 0.05, 3), np.array([0.1, 0.0, 9.81]) + rng.normal(0, 0.3, 3),
                                      np.zeros(k), contact, tuple(cassie.feet)))
    for est in (fast, ref):
        est.reset(q0, np.zeros(nv), readings[0])
    worst = 0.0
    for r in readings[1:]:
        (qa, va), (qb, vb) = fast.update(r), ref.update(r)
        worst = max(worst, float(np.abs(qa - qb).max()), float(np.abs(va - vb).max()))
    assert worst < 1e-9, worst
