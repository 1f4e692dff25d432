"""Cassie walks at a commanded velocity: S2S stepping on the TSC-QP, real engines."""

import numpy as np
import pytest
from example_runs import run_example, run_script

import robots
from harness.commands import VelocityProfile, parse_profile
from harness.quality import QUALITY_KEYS
from walking import WalkingConfig, WalkingController


def run(tmp_path, *args):
    return run_example("walk", tmp_path / "run", *args)


def plateau_error(summary, k=-1):
    pl = summary["plateaus"][k]
    assert pl["measured"] is not None, "no velocity measured: too few steps on the plateau"
    return np.abs(pl["error"])


@pytest.mark.slow
def test_short_walk_tracks_velocity_mujoco(tmp_path):
    summary = run(tmp_path, "--controller", "adaptive-state", "--profile", "0.5:0:10")
    # the walk's own figure (the runs below take --no-plot: nobody looks at theirs)
    assert "plot_error" not in summary and (tmp_path / "run" / "plot.png").stat().st_size > 20_000
    assert not summary["fell"]
    assert summary["steps"] > 30
    err = plateau_error(summary)
    assert err[0] < 0.1 and err[1] < 0.1, summary["plateaus"]
    quality = summary["quality"]
    assert set(quality) == set(QUALITY_KEYS)
    assert all(quality[k] is not None for k in QUALITY_KEYS), quality
    assert 0.0 <= quality["torque_saturation_share"] <= 1.0 and quality["qp_failures"] == summary["qp_failures"]
    # the low level holds the gait (#22's nominal targets; the low level of 8f486d5 gave 7 cm, 6.0 and 5.2 deg)
    assert quality["com_height_error_rms_m"] <= 0.01 and quality["com_height_error_max_m"] <= 0.03, quality
    assert quality["pelvis_roll_max_deg"] <= 4.0 and quality["pelvis_pitch_max_deg"] <= 3.0, quality


@pytest.mark.slow
def test_short_walk_pybullet(tmp_path):
    summary = run(tmp_path, "--backend", "pybullet", "--controller", "adaptive-state", "--profile", "0.5:0:8",
                  "--no-plot")
    assert not summary["fell"]
    err = plateau_error(summary)
    assert err[0] < 0.1 and err[1] < 0.1, summary["plateaus"]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_lateral_gait(tmp_path, backend):
    """The lateral E1 gait (T = 0.4 s, z0 = 0.65 m) walks sideways at 0.2 m/s."""
    summary = run(tmp_path, "--preset", "lateral", "--backend", backend, "--profile", "0:0:2,0:0.2:5",
                  "--no-plot")
    assert not summary["fell"]
    assert summary["t_ssp"] == 0.4 and summary["z0"] == 0.65
    err = plateau_error(summary)
    assert err[0] < 0.1 and err[1] < 0.1, summary["plateaus"]


def test_profile_and_bad_arguments():
    assert parse_profile("0:0:1,0.5:0.1:2") == [(0.0, 0.0, 0.0, 1.0), (0.5, 0.1, 0.0, 2.0)]
    # four fields: vx:vy:wz:seconds, mixed with three-field entries
    assert parse_profile("0:0:0.5:10,0.5:0:2") == [(0.0, 0.0, 0.5, 10.0), (0.5, 0.0, 0.0, 2.0)]
    for bad, match in (("0.5:0", "bad profile entry '0.5:0'"), ("0:0:0:0:1", "expected vx:vy:seconds or"),
                       ("0:0:nan:1", "finite"), ("0:0:0.5:0", r"duration must be in \(0, 100000\] s"),
                       ("0:0:9:1", r"\|wz\| must be <= 2"), ("0:0:a:1", "expected vx:vy:seconds or")):
        with pytest.raises(ValueError, match=match):
            parse_profile(bad)
    res = run_script("walk", "--controller", "mpc")
    assert res.returncode == 2 and "--controller" in res.stderr
    with pytest.raises(ValueError, match="t_ssp"):
        WalkingConfig(t_ssp=-0.3)
    with pytest.raises(ValueError, match="impact_time must be 'nominal' or 'measured', got 'soon'"):
        WalkingConfig(impact_time="soon")
    with pytest.raises(ValueError, match="unknown stepping controller 'mpc'"):
        WalkingConfig(controller="mpc")
    with pytest.raises(ValueError, match="feet 'left' and 'right'"):
        WalkingController(_one_footed())


def _one_footed():
    """A model whose feet are not named left/right (the G1's are, so rename one)."""
    import copy

    g1 = copy.copy(robots.load("g1"))
    g1.description = copy.deepcopy(g1.description)
    for c in g1.description.contacts:
        if c.foot == "left":
            c.foot = "front"
    return g1


def test_velocity_profile_rate_limit():
    prof = VelocityProfile([(1.0, 0.0, 5.0)], t0=1.0, rate=0.5)
    cmds = [prof(t, 0.01) for t in np.arange(0.0, 4.0, 0.01)]
    assert cmds[50][0] == 0.0  # before t0
    assert np.max(np.abs(np.diff(np.array(cmds)[:, 0]))) <= 0.5 * 0.01 + 1e-12
    assert cmds[-1][0] == pytest.approx(1.0)
    turn = VelocityProfile([(0.0, 0.0, 0.5, 5.0)], t0=0.0, rate=0.5, yaw_rate=1.0)
    wz = np.array([turn(t, 0.01)[2] for t in np.arange(0.0, 1.0, 0.01)])
    assert np.max(np.diff(wz)) <= 1.0 * 0.01 + 1e-12 and wz[-1] == pytest.approx(0.5)
