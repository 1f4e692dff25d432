"""Paths and the pure-pursuit follower (kinematic unicycle: no simulator needed)."""

import numpy as np
import pytest

from planners import Path, PurePursuit, PurePursuitConfig, figure_eight_path, square_path


def test_path_geometry():
    sq = square_path(2.0)
    assert sq.length == pytest.approx(8.0)
    assert sq.point(3.0) == pytest.approx([2.0, 1.0])
    assert sq.point(100.0) == pytest.approx([0.0, 0.0])  # clipped to the end (closed: the start)
    s, d = sq.project(np.array([1.0, -0.3]))
    assert (s, d) == pytest.approx((1.0, 0.3))
    # the window keeps the projection in order where the path passes twice
    s, _ = sq.project(np.array([0.05, 0.5]), s_min=5.0)
    assert s == pytest.approx(7.5)
    assert sq.cross_track(np.array([[1.0, 0.1], [2.2, 1.0], [1.0, 1.0]])) == pytest.approx([0.1, 0.2, 1.0])
    f8 = figure_eight_path(1.0)
    assert f8.length == pytest.approx(2 * np.pi, rel=2e-3)
    assert np.abs(f8.points[:, 1]).max() == pytest.approx(1.0, abs=1e-3)  # two lobes of 1 m
    assert f8.points[0] == pytest.approx([0.0, 0.0])


@pytest.mark.parametrize("bad, match", [
    (np.zeros((1, 2)), "n >= 2"),
    (np.zeros((3, 3)), "n >= 2"),
    (np.array([[0.0, 0.0], [np.nan, 1.0]]), "finite"),
    (np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0]]), "coincide"),
])
def test_bad_paths(bad, match):
    with pytest.raises(ValueError, match=match):
        Path(bad)


def _follow(path, config, dt=0.01, t_max=120.0):
    pp = PurePursuit(path, config)
    x = np.zeros(3)
    track, cmds = [], []
    t = 0.0
    while not pp.finished and t < t_max:
        c = pp.command(x, dt)
        cmds.append(c)
        x += dt * np.array([np.cos(x[2]) * c[0] - np.sin(x[2]) * c[1], np.sin(x[2]) * c[0] + np.cos(x[2]) * c[1],
                            c[2]])
        track.append(x[:2].copy())
        t += dt
    return pp, np.array(track), np.array(cmds), t


@pytest.mark.parametrize("path", [square_path(2.0), figure_eight_path(1.0)], ids=["square", "figure8"])
def test_pure_pursuit_follows_and_finishes(path):
    cfg = PurePursuitConfig(v_max=0.4, omega_max=0.6)
    pp, track, cmds, t = _follow(path, cfg)
    assert pp.finished and t < 60.0
    err = path.cross_track(track)
    assert np.sqrt(np.mean(err**2)) < 0.06 and err.max() < 0.15
    # limits respected: speed, yaw rate and their rates
    assert cmds[:, 0].max() <= cfg.v_max + 1e-9 and np.abs(cmds[:, 2]).max() <= cfg.omega_max + 1e-9
    assert np.abs(cmds[:, 1]).max() <= cfg.vy_max + 1e-9
    assert np.abs(np.diff(cmds[:, 0])).max() <= cfg.accel * 0.01 + 1e-9
    assert np.abs(np.diff(cmds[:, 2])).max() <= cfg.yaw_accel * 0.01 + 1e-9
    assert np.linalg.norm(track[-1]) < cfg.goal_tolerance + 0.02  # closed paths end where they start


def test_sideways_command_removes_a_crab_drift():
    """A robot whose walking direction is 5 deg right of its heading: the sideways command keeps
    it on a straight path (without it, pure pursuit leaves a steady offset)."""
    path = Path(np.array([[0.0, 0.0], [6.0, 0.0]]))
    errs = {}
    for gain in (0.0, 1.0):
        pp = PurePursuit(path, PurePursuitConfig(lateral_gain=gain))
        x = np.zeros(3)
        track = []
        for _ in range(1500):
            c = pp.command(x, 0.01)
            crab = x[2] - np.radians(5.0)  # the direction it really walks
            x += 0.01 * np.array([np.cos(crab) * c[0] - np.sin(x[2]) * c[1], np.sin(crab) * c[0] + np.cos(x[2]) * c[1],
                                  c[2]])
            track.append(x[:2].copy())
        errs[gain] = path.cross_track(np.array(track)[-300:]).mean()
    assert errs[1.0] < 0.6 * errs[0.0]  # 1.6 cm against 3.1 cm


def test_pure_pursuit_turns_in_place_at_a_sharp_corner():
    path = Path(np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]))
    pp, track, cmds, _ = _follow(path, PurePursuitConfig(lookahead=0.3))
    assert pp.finished
    assert path.cross_track(track).max() < 0.12
    with pytest.raises(ValueError, match="pose"):
        pp.command(np.array([0.0, np.nan, 0.0]), 0.01)
