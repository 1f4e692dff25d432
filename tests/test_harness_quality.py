"""harness.quality: the walking-quality figures on synthetic series with known answers."""

import numpy as np
import pytest

from harness.quality import QUALITY_KEYS, landing_errors, stance_slips, walking_quality
from robots.spatial import base_roll_pitch, matrix_to_quat_wxyz, rpy_to_matrix


def _series(n=5000, dt=1e-3, T=0.3):
    t = np.arange(n) * dt
    z = 0.75 + 0.02 * np.sin(2 * np.pi * t / T)  # COM height swinging 4 cm peak to peak
    com = np.c_[0.5 * t, np.zeros(n), z]
    q = np.zeros((n, 7))
    roll, pitch = np.radians(2.0) * np.sin(t), np.radians(-3.0) * np.cos(t)
    for i in range(n):
        w, x, y, zq = matrix_to_quat_wxyz(rpy_to_matrix([roll[i], pitch[i], 0.3]))
        q[i, 3:7] = x, y, zq, w
    step_t = np.arange(T, t[-1], T)
    k = np.searchsorted(step_t, t, side="right")  # steps done by each tick
    stance = k % 2
    sole = np.zeros((n, 3))
    sole[:, 0] = 0.15 * k + 0.001 * (t - np.r_[0.0, step_t][k]) / T  # 1 mm creep per stance
    target = np.zeros((n, 3))
    target[:, 0] = 0.15 * (k + 1) + 0.004  # planned 4 mm beyond where the next foot lands
    foothold = np.c_[0.15 * np.arange(1, len(step_t) + 1), np.zeros((len(step_t), 2))]
    swing = np.zeros((n, 3))
    ref = swing + [0.0, 0.0, 0.01]
    tau = np.zeros((n, 2))
    tau[::10, 1] = 5.0  # every 10th tick at the limit
    return dict(t=t, com=com, q=q, stance=stance, stance_sole=sole, swing_foot=swing, swing_ref=ref,
                target_foothold=target, step_t=step_t, step_foothold=foothold, tau=tau,
                torque_limit=np.array([10.0, 5.0]), z0=0.75, t_ssp=T, qp_failures=2)


def test_figures_of_a_known_series():
    s = _series()
    out = walking_quality(**s)
    assert tuple(out) == QUALITY_KEYS
    assert out["com_height_mean_m"] == pytest.approx(0.75, abs=1e-3)
    assert out["com_height_p2p_m"] == pytest.approx(0.04, abs=1e-4)
    assert out["com_height_std_m"] == pytest.approx(0.02 / np.sqrt(2), rel=1e-2)
    assert out["com_height_error_rms_m"] == pytest.approx(0.02 / np.sqrt(2), rel=1e-2)
    assert out["com_height_error_max_m"] == pytest.approx(0.02, abs=1e-4)
    assert out["pelvis_roll_max_deg"] == pytest.approx(2.0, rel=1e-4)  # 2 |sin t| peaks at t = 3 pi / 2 in [3, 5)
    assert out["pelvis_pitch_max_deg"] == pytest.approx(3.0 * max(abs(np.cos(np.arange(3.0, 5.0, 1e-3)))), rel=1e-3)
    assert out["swing_tracking_rms_m"] == pytest.approx(0.01)
    assert out["landing_error_median_m"] == pytest.approx(0.004, abs=1e-9)
    assert out["touchdown_ratio_median"] == pytest.approx(1.0)
    assert out["touchdown_ratio_iqr"] == pytest.approx(0.0, abs=1e-9)
    assert out["torque_saturation_share"] == pytest.approx(0.1, abs=1e-3)
    assert out["stance_slip_p95_m"] == pytest.approx(0.001, abs=5e-5)
    assert out["qp_failures"] == 2
    assert out["qp_failures_per_1000_ticks"] == pytest.approx(0.4)


def test_window_leaves_out_the_start():
    s = _series()
    s["com"][:2000, 2] = 0.3  # a crouch before t = 2 s is not part of the walk
    assert walking_quality(**s)["com_height_error_max_m"] == pytest.approx(0.02, abs=1e-4)
    assert walking_quality(**s, t_from=0.0)["com_height_error_max_m"] > 0.4


def test_nothing_to_measure_gives_none():
    s = _series(n=1000)  # 1 s: nothing after t = 3 s
    out = walking_quality(**s)
    assert out["com_height_mean_m"] is None and out["landing_error_median_m"] is None
    assert out["qp_failures"] == 2


def test_roll_pitch_helper_matches_rpy():
    for rpy in ([0.1, -0.2, 2.0], [-0.4, 0.3, -1.0]):
        w, x, y, z = matrix_to_quat_wxyz(rpy_to_matrix(rpy))
        roll, pitch = base_roll_pitch(np.array([0, 0, 0, x, y, z, w]))
        assert roll == pytest.approx(rpy[0]) and pitch == pytest.approx(rpy[1])


def test_slips_and_landing_errors():
    stance = np.array([0, 0, 0, 1, 1, 0])
    sole = np.array([[0, 0, 0], [0.01, 0, 0], [0.0, 0.02, 0], [1, 1, 0], [1, 1, 0], [2, 0, 0]], float)
    np.testing.assert_allclose(stance_slips(stance, sole), [0.02, 0.0, 0.0])
    t = np.arange(6.0)
    target = np.c_[t, t, t]
    np.testing.assert_allclose(landing_errors(t, target, np.array([2.0, 0.0]), np.array([[1.0, 2.0, 0.0], [9, 9, 9]])),
                               [1.0])


def test_saturation_per_joint_and_torso_tilt():
    s = _series()
    n = len(s["t"])
    out = walking_quality(**s, joint_names=["hip", "ankle"])
    assert out["torque_saturation_by_joint"] == pytest.approx({"hip": 0.0, "ankle": 0.1}, abs=1e-3)
    assert out["torque_saturation_max_joint_share"] == pytest.approx(0.1, abs=1e-3)
    # without a torso frame the torso is the base
    assert out["torso_pitch_max_deg"] == pytest.approx(out["pelvis_pitch_max_deg"])
    # a torso pitched 4 deg forward and back at 1 Hz, rolled 1 deg, yawed as it likes
    t = s["t"]
    rot = np.array([rpy_to_matrix([np.radians(1.0), np.radians(4.0) * np.sin(2 * np.pi * ti), 0.7 * ti]) for ti in t])
    out = walking_quality(**s, torso_rotation=rot)
    assert out["torso_pitch_max_deg"] == pytest.approx(4.0, rel=1e-3)
    assert out["torso_roll_max_deg"] == pytest.approx(1.0, rel=1e-3)
    assert out["torso_pitch_rms_deg"] == pytest.approx(4.0 / np.sqrt(2), rel=1e-2)
    assert out["torque_saturation_by_joint"] == {"motor_0": 0.0, "motor_1": pytest.approx(0.1, abs=1e-3)}
    with pytest.raises(ValueError, match="joint_names: 3 names for 2 motors"):
        walking_quality(**s, joint_names=["a", "b", "c"])
    assert n == len(rot)


def test_median_of_the_per_joint_shares():
    from harness.quality import quality_median

    runs = [{"torque_saturation_by_joint": {"a": 0.1, "b": 0.0}, "torso_pitch_max_deg": 2.0},
            {"torque_saturation_by_joint": {"a": 0.3, "b": 0.2}, "torso_pitch_max_deg": 4.0},
            {"torque_saturation_by_joint": {"a": 0.2}, "torso_pitch_max_deg": None}]
    med = quality_median(runs)
    assert med["torque_saturation_by_joint"] == pytest.approx({"a": 0.2, "b": 0.1})
    assert med["torso_pitch_max_deg"] == pytest.approx(3.0)
    assert set(med) == set(QUALITY_KEYS)
