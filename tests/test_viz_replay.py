"""viz.replay and examples/replay.py without a browser: reading runs, markers per row, pacing."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from viz.replay import Series, load_series, replay

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class FakeViewer:
    """Records update() calls; draws at most rate_hz (not enforced: replay passes force=True)."""

    def __init__(self, robot, rate_hz=50.0):
        self.robot, self.rate_hz, self.calls = robot, rate_hz, []

    def update(self, t, q, force=False, **markers):
        self.calls.append((t, q.copy(), markers, force))
        return True


class FakeTime:
    def __init__(self):
        self.now = 0.0

    def clock(self):
        return self.now

    def sleep(self, dt):
        self.now += dt


def write_run(folder, robot, n=50, with_summary=True):
    t = np.arange(n) * 0.01
    q = np.tile(robot.q_stand, (n, 1))
    com = np.tile([0.0, 0.0, 0.9], (n, 1))
    com[5] = np.nan
    swing = np.full((n, 3), np.nan)
    swing[10:20] = [0.2, 0.1, 0.05]
    footholds = np.full((n, 4, 3), np.nan)
    footholds[:, 0] = [0.0, 0.1, 0.0]
    forces = np.zeros((n, len(robot.contacts), 6))
    forces[:, :, 5] = 80.0
    push = np.full((n, 3), np.nan)
    push[30:] = [0.0, 50.0, 0.0]
    np.savez(os.path.join(folder, "timeseries.npz"), t=t, q=q, com=com, swing_ref=swing, footholds=footholds,
             contact_forces=forces, external_force=push, unrelated=np.zeros(n))
    if with_summary:
        with open(os.path.join(folder, "summary.json"), "w") as fh:
            json.dump({"robot": f"{robot.name}+payload10", "fell": False}, fh)


def test_load_series_and_markers(tmp_path, cassie):
    write_run(tmp_path, cassie)
    s = load_series(str(tmp_path))
    assert len(s) == 50 and s.q.shape == (50, cassie.model.nq) and s.robot == "cassie"
    assert "unrelated" not in s.columns
    names = [c.name for c in cassie.contacts]
    m = s.markers(12, names)
    np.testing.assert_allclose(m["swing_ref"], [0.2, 0.1, 0.05])
    assert len(m["footholds"]) == 1
    assert set(m["contact_forces"]) == set(names)
    assert "external_force" not in m
    assert "com" not in s.markers(5, names)                        # NaN row: not shown
    point, force = s.markers(40, names)["external_force"]
    np.testing.assert_allclose(point, cassie.q_stand[:3])           # drawn at the base by default
    np.testing.assert_allclose(force, [0, 50, 0])
    # the NPZ file itself works too
    assert len(load_series(str(tmp_path / "timeseries.npz"))) == 50


def test_load_series_rejects_bad_files(tmp_path):
    np.savez(tmp_path / "a.npz", t=np.arange(3.0))
    with pytest.raises(KeyError):
        load_series(str(tmp_path / "a.npz"))
    with pytest.raises(FileNotFoundError):
        load_series(str(tmp_path / "missing"))
    with pytest.raises(ValueError):
        Series(np.array([0.0, 2.0, 1.0]), np.zeros((3, 7)))


def test_replay_paces_on_the_clock_and_ends_on_the_last_row(tmp_path, cassie):
    write_run(tmp_path, cassie, n=101)                          # 1.0 s of data
    s = load_series(str(tmp_path))
    viewer, fake = FakeViewer(cassie, rate_hz=50.0), FakeTime()
    frames = replay(viewer, s, speed=2.0, clock=fake.clock, sleep=fake.sleep)
    times = [c[0] for c in viewer.calls]
    assert times[-1] == pytest.approx(1.0) and frames == len(viewer.calls)
    assert fake.now == pytest.approx(0.5, abs=0.03)              # 1 s of data at 2x
    assert np.all(np.diff(times) > 0) and all(c[3] for c in viewer.calls)
    viewer2, fake2 = FakeViewer(cassie), FakeTime()
    replay(viewer2, s, duration=0.3, clock=fake2.clock, sleep=fake2.sleep)
    assert viewer2.calls[-1][0] == pytest.approx(0.3)


def test_replay_script_without_meshcat_server_says_so(tmp_path, cassie):
    write_run(tmp_path, cassie, with_summary=False)
    proc = subprocess.run([sys.executable, os.path.join(REPO, "examples", "replay.py"), str(tmp_path),
                           "--viz", "tcp://127.0.0.1:1"], capture_output=True, text=True, timeout=120)
    lines = proc.stdout.strip().splitlines()
    assert proc.returncode == 0, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("meshcat: unavailable"), proc.stdout


def test_replay_script_help():
    proc = subprocess.run([sys.executable, os.path.join(REPO, "examples", "replay.py"), "--help"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "--speed" in proc.stdout and "--hold" in proc.stdout
