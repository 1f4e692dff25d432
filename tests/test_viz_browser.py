"""The viewer seen in a real browser: replay a small run with --viz and screenshot it in headless Chromium.

``examples/replay.py`` runs as a subprocess on an NPZ made here (Cassie standing, bobbing and
drifting a little), starts its own meshcat server (meshcat picks free ports, loopback only)
and holds it after the replay. Chromium (driven over the DevTools pipe, see viz.browser)
opens the printed address, waits for the scene, and takes screenshot A; the test then hides
the robot through the server's ZMQ address (also printed) and takes screenshot B of the same
page. The robot is drawn if A is not blank and differs from B around the image centre.
"""

from __future__ import annotations

import os
import re
import select
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("meshcat")

from viz.browser import Chromium, find_chromium  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.skipif(find_chromium() is None,
                                reason="no chromium binary on PATH (.ci/run installs Debian's chromium)")

COUNT_MESHES_JS = "(() => { let n = 0; viewer.scene.traverseVisible(o => { if (o.isMesh) n++; }); return n; })()"


def make_run(folder, robot) -> None:
    t = np.arange(0.0, 1.5, 0.01)
    q = np.tile(robot.q_stand, (t.size, 1))
    q[:, 0] += 0.05 * t                          # drift forward
    q[:, 2] += 0.02 * np.sin(2 * np.pi * t)      # bob
    com = np.array([robot.com(x) for x in q])
    np.savez(os.path.join(folder, "timeseries.npz"), t=t, q=q, com=com)


def read_until(proc, pattern: str, timeout: float, seen: list[str]) -> re.Match:
    """Read the child's stdout lines until one matches ``pattern`` (bounded by ``timeout`` s)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if not line:
                break
            seen.append(line.rstrip())
            m = re.search(pattern, line)
            if m:
                return m
        elif proc.poll() is not None:
            break
    pytest.fail(f"no line matching {pattern!r} within {timeout} s; replay printed: {seen}")


def png(path) -> np.ndarray:
    import matplotlib.image

    return matplotlib.image.imread(path)[..., :3]


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_replay_draws_cassie_in_headless_chromium(tmp_path, cassie):
    from meshcat.commands import SetProperty
    from meshcat.path import Path

    from viz.channel import Channel

    make_run(tmp_path, cassie)
    proc = subprocess.Popen([sys.executable, os.path.join(REPO, "examples", "replay.py"), str(tmp_path),
                             "--viz", "--hold", "120"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, cwd=tmp_path)
    seen: list[str] = []
    try:
        m = read_until(proc, r"meshcat: open (http://127\.0\.0\.1:(\d+)/static/) \(zmq (tcp://127\.0\.0\.1:\d+)\)",
                       90, seen)
        url, port, zmq_url = m.group(1), int(m.group(2)), m.group(3)
        read_until(proc, r"replay: done", 60, seen)

        with Chromium(size=(800, 600), timeout=60) as browser:
            browser.open(url)
            received = browser.wait_for_scene(quiet=1.0, timeout=60)
            meshes = browser.evaluate(COUNT_MESHES_JS)
            browser.screenshot(str(tmp_path / "robot.png"))

            channel = Channel(zmq_url)
            channel.send(SetProperty("visible", False, Path(("meshcat", "stepwise", "robot"))))
            assert channel.sync(10.0)
            channel.close()
            browser.wait_for_scene(quiet=0.5, timeout=30, minimum=received + 1)
            meshes_hidden = browser.evaluate(COUNT_MESHES_JS)
            browser.screenshot(str(tmp_path / "hidden.png"))

        n_visuals = sum(len(b.visuals) for b in cassie.description.bodies)
        assert meshes >= n_visuals, f"the page holds {meshes} visible meshes, the robot alone has {n_visuals}"
        assert meshes_hidden <= meshes - n_visuals

        a, b = png(tmp_path / "robot.png"), png(tmp_path / "hidden.png")
        assert a.shape == (600, 800, 3)
        # not blank: a real picture with many colours
        assert a.std() > 0.05 and len(np.unique((a * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 200
        # the robot: pixels that change when only the robot is hidden, around the image centre
        changed = np.abs(a - b).sum(axis=-1) > 0.15
        fraction = changed.mean()
        rows, cols = np.nonzero(changed)
        assert fraction > 0.01, f"only {fraction:.2%} of the pixels show the robot ({tmp_path})"
        assert 150 < rows.mean() < 450 and 200 < cols.mean() < 600, (rows.mean(), cols.mean())
        print(f"\nrobot covers {fraction:.1%} of the screenshot; {meshes} meshes; {received} messages; {tmp_path}")
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        proc.stdout.close()
    # the replay stopped the server it started
    deadline = time.monotonic() + 10
    while port_open(port) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not port_open(port), f"the meshcat server on port {port} outlived the replay"
