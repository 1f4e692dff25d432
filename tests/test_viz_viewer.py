"""viz without a browser: message packing, marker math, the viewer's drawing logic, servers."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

pytest.importorskip("meshcat")

import viz  # noqa: E402
from viz import shapes  # noqa: E402
from viz.channel import Channel, pack_set_transform, transform_prefix  # noqa: E402
from viz.viewer import ROOT, Viewer  # noqa: E402



class RecordingChannel:
    """Stands in for viz.channel.Channel: keeps every command as (type, path, decoded data)."""

    def __init__(self) -> None:
        self.commands: list[tuple[str, str, dict]] = []
        self.pending = 0

    def send_raw(self, kind, path, payload):
        kind, path = (x.decode() if isinstance(x, bytes) else x for x in (kind, path))
        self.commands.append((kind, path, umsgpack.unpackb(payload)))
        return True

    def send(self, command):
        data = command.lower()
        return self.send_raw(data["type"], data["path"], umsgpack.packb(data))

    def set_transform(self, prefix, path, matrix):
        return self.send_raw("set_transform", path, pack_set_transform(prefix, matrix))

    def drain(self):
        return self.pending

    def flush(self):
        return True

    def discard(self):
        pass

    def sync(self, timeout=10.0):
        return True

    def close(self):
        pass

    def clear(self):
        self.commands.clear()

    def last(self, kind, path):
        hits = [d for k, p, d in self.commands if k == kind and p == path]
        return hits[-1] if hits else None


def matrix_of(data: dict) -> np.ndarray:
    return np.array(data["matrix"]).reshape(4, 4).T


@pytest.fixture
def recorded(cassie):
    channel = RecordingChannel()
    viewer = Viewer(cassie, channel, "http://127.0.0.1:0/static/", "tcp://127.0.0.1:0")
    return viewer, channel


# ------------------------------------------------------------------ packing and math
def test_fast_set_transform_is_meshcat_bytes():
    from meshcat.commands import SetTransform
    from meshcat.path import Path

    rng = np.random.default_rng(0)
    for path in ("/meshcat/a", "/meshcat/stepwise/robot/left-achilles-rod-with-a-long-name/0"):
        m = rng.normal(size=(4, 4))
        ours = pack_set_transform(transform_prefix(path), m)
        theirs = umsgpack.packb(SetTransform(m, Path(tuple(path.split("/")[1:]))).lower())
        assert ours == theirs


def test_arrow_tip_and_axis():
    rng = np.random.default_rng(1)
    for _ in range(20):
        start, vec = rng.normal(size=3), rng.normal(size=3)
        shaft, head = shapes.arrow_transforms(start, vec, head_length=0.05)
        d = vec / np.linalg.norm(vec)
        # the head cone (height 0.05 along its y) ends at start + vec
        tip = head @ np.array([0.0, 0.025, 0.0, 1.0])
        np.testing.assert_allclose(tip[:3], start + vec, atol=1e-12)
        # the unit shaft spans start .. start + (|vec| - head) along d
        np.testing.assert_allclose((shaft @ [0, -0.5, 0, 1])[:3], start, atol=1e-12)
        np.testing.assert_allclose((shaft @ [0, 0.5, 0, 1])[:3], start + d * (np.linalg.norm(vec) - 0.05), atol=1e-12)
    for d in rng.normal(size=(20, 3)):
        r = shapes.rotation_y_to(d)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        np.testing.assert_allclose(r[:, 1], d / np.linalg.norm(d), atol=1e-12)
    r = shapes.rotation_y_to([0.0, -1.0, 0.0])
    np.testing.assert_allclose(r @ [0, 1, 0], [0, -1, 0])
    assert shapes.arrow_transforms(np.zeros(3), np.zeros(3), 0.05) is None


@pytest.mark.parametrize("axis", ["x", "y"])
def test_floor_matches_backend_slope_convention(axis):
    slope = 0.1
    a = np.array([1.0, 0, 0]) if axis == "x" else np.array([0, 1.0, 0])
    quat = pin.Quaternion(np.cos(slope / 2), *(np.sin(slope / 2) * a))  # [sin(s/2) axis, cos(s/2)] as in backends
    np.testing.assert_allclose(shapes.floor_rotation(slope, axis), quat.toRotationMatrix(), atol=1e-12)


def test_primitive_and_mesh_visuals(tmp_path):
    import meshcat.geometry as mg

    from robots.description import Geometry
    from viz.viewer import _geometry_object

    eye = np.eye(4)
    assert isinstance(_geometry_object(Geometry("box", eye, size=np.array([0.1, 0.2, 0.3]))), mg.Box)
    assert isinstance(_geometry_object(Geometry("sphere", eye, size=np.array([0.1]))), mg.Sphere)
    assert isinstance(_geometry_object(Geometry("cylinder", eye, size=np.array([0.05, 0.4]))), mg.Cylinder)
    obj = tmp_path / "tri.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert _geometry_object(Geometry("mesh", eye, mesh=str(obj))) is not None
    assert _geometry_object(Geometry("mesh", eye, mesh=str(tmp_path / "x.ply"))) is None
    assert _geometry_object(Geometry("box", eye, size=None)) is None


# ------------------------------------------------------------------ viewer logic (recorded commands)
def test_robot_loaded_once_and_bodies_follow_kinematics(recorded, cassie):
    viewer, channel = recorded
    meshes = [p for k, p, _ in channel.commands if k == "set_object" and p.startswith(f"{ROOT}/robot/")]
    n_visuals = sum(len(b.visuals) for b in cassie.description.bodies)
    assert len(meshes) == n_visuals > 20
    channel.clear()
    rng = np.random.default_rng(2)
    q = cassie.random_configuration(rng)
    q[:3] = [0.3, -0.2, 0.9]
    assert viewer.update(0.0, q, force=True)
    assert not [c for c in channel.commands if c[0] == "set_object" and "/robot/" in c[1]]
    data = cassie.model.createData()
    pin.framesForwardKinematics(cassie.model, data, q)
    for body in ("pelvis", "left-foot", "right-shin"):
        sent = matrix_of(channel.last("set_transform", f"{ROOT}/robot/{body}"))
        np.testing.assert_allclose(sent, data.oMf[cassie.model.getFrameId(body)].homogeneous, atol=1e-12)


def test_update_is_throttled(recorded, cassie):
    viewer, channel = recorded
    viewer.rate_hz = 20.0
    assert viewer.update(0.0, cassie.q_stand)
    assert not viewer.update(0.001, cassie.q_stand)          # too soon: nothing sent
    n = len(channel.commands)
    assert not viewer.update(0.002, cassie.q_stand)
    assert len(channel.commands) == n
    assert viewer.update(0.003, cassie.q_stand, force=True)
    time.sleep(0.06)
    assert viewer.update(0.004, cassie.q_stand)
    assert viewer.frames == 3 and viewer.t == 0.004


def test_markers_shown_when_given_hidden_when_left_out(recorded, cassie):
    viewer, channel = recorded
    q = cassie.q_stand
    com = cassie.com(q)
    forces = {c.name: (cassie.frame_position(q, c.name), np.array([0.0, 0.0, 80.0])) for c in cassie.contacts}
    viewer.update(0.0, q, com=com, footholds=[[0, 0.1, 0], [0.3, -0.1, 0]], target_foothold=[0.5, 0.1, 0],
                  swing_ref=[0.3, 0.1, 0.1], predicted_state=np.r_[com, 0.4, 0.0, 0.0], contact_forces=forces,
                  external_force=(q[:3], np.array([0.0, 100.0, 0.0])), force=True)

    def visible(name):
        d = channel.last("set_property", f"{ROOT}/{name}")
        return d["value"] if d else None

    for name in ("com", "swing_ref", "target_foothold", "predicted", "footholds/0", "footholds/1",
                 "external_force", "contact_forces/left-toe"):
        assert visible(name) is True, name
    np.testing.assert_allclose(matrix_of(channel.last("set_transform", f"{ROOT}/com"))[:3, 3], com)
    # the external force arrow: 100 N at force_scale, pointing +y from the base
    head = matrix_of(channel.last("set_transform", f"{ROOT}/external_force/head"))
    tip = head @ np.array([0, 0.5 * viewer._head_length(0.012), 0, 1])  # the cone's tip, local +y
    np.testing.assert_allclose(tip[:3], q[:3] + [0, 100 * viewer.force_scale, 0], atol=1e-9)

    viewer.update(0.1, q, com=com, footholds=[[0, 0.1, 0]], force=True)
    assert visible("com") is True
    for name in ("swing_ref", "target_foothold", "predicted", "footholds/1", "external_force",
                 "contact_forces/left-toe"):
        assert visible(name) is False, name
    channel.clear()
    viewer.update(0.2, q, com=com, footholds=[[0, 0.1, 0]], force=True)
    assert not [c for c in channel.commands if c[0] == "set_property"]  # visibility sent on change only
    assert channel.last("set_transform", f"{ROOT}/com") is None       # unchanged marker: not re-sent
    # a zero force hides its arrow; the same push again shows it without re-placing it
    viewer.update(0.25, q, external_force=(q[:3], np.array([0.0, 100.0, 0.0])), force=True)
    assert visible("external_force") is True
    viewer.update(0.3, q, external_force=(q[:3], np.zeros(3)), force=True)
    assert visible("external_force") is False
    viewer.update(0.4, q, external_force=(q[:3], np.array([0.0, 100.0, 0.0])), force=True)
    assert visible("external_force") is True


def test_floor_slope_and_bad_input(recorded, cassie):
    viewer, channel = recorded
    viewer.set_floor(0.1, "y")
    pose = matrix_of(channel.last("set_transform", f"{ROOT}/floor"))
    np.testing.assert_allclose(pose[:3, :3], shapes.floor_rotation(0.1, "y"))
    assert channel.last("set_property", "/Grid")["value"] is False
    flat = shapes.floor_rotation(0.0, "y")
    viewer.set_floor()
    np.testing.assert_allclose(matrix_of(channel.last("set_transform", f"{ROOT}/floor"))[:3, :3], flat)
    with pytest.raises(ValueError):
        viewer.set_floor(0.1, "z")
    with pytest.raises(ValueError):
        viewer.update(0.0, np.zeros(5), force=True)
    q = cassie.q_stand.copy()
    q[0] = np.nan
    assert not viewer.update(0.0, q, force=True)  # a blown-up state is not drawn


def test_view_follows_the_base(recorded, cassie):
    viewer, channel = recorded
    q = cassie.q_stand.copy()
    q[:3] = [2.0, -1.0, 0.9]
    viewer.update(0.0, q, force=True)
    np.testing.assert_allclose(matrix_of(channel.last("set_transform", ROOT))[:3, 3], -(q[:3] - [0, 0, 0.4]))
    channel.clear()
    viewer.follow = False
    q[0] += 1.0
    viewer.update(0.1, q, force=True)
    assert channel.last("set_transform", ROOT) is None


def test_lagging_server_drops_frames(recorded, cassie):
    viewer, channel = recorded
    channel.pending = 10_000
    assert not viewer.update(0.0, cassie.q_stand, force=True)
    assert viewer.skipped == 1
    channel.pending = 0
    assert viewer.update(0.0, cassie.q_stand, force=True)


# ------------------------------------------------------------------ real servers
def test_open_viewer_new_server(cassie, capsys):
    viewer = viz.open_viewer(cassie)
    out = capsys.readouterr().out.strip().splitlines()
    assert viewer is not None, out
    try:
        assert len(out) == 1 and out[0].startswith("meshcat: open http://127.0.0.1:")
        assert viewer.web_url in out[0] and viewer.zmq_url.startswith("tcp://127.0.0.1:")
        assert viewer.update(0.0, cassie.q_stand, com=cassie.com(cassie.q_stand), force=True)
        assert viewer.sync(5.0)
        # a second viewer draws into the same server through its ZMQ URL
        other = viz.open_viewer(cassie, viewer.zmq_url)
        assert other is not None and other.web_url == viewer.web_url
        other.close()
        server = viewer._server
    finally:
        viewer.close()
    assert server.proc.poll() is not None  # close() stopped the server this viewer started


def test_open_viewer_none_means_no_viewer(cassie, capsys):
    assert viz.open_viewer(cassie, None) is None
    assert capsys.readouterr().out == ""


def test_open_viewer_without_server_says_so_and_returns_none(cassie, capsys, monkeypatch):
    import viz.channel

    monkeypatch.setattr(viz.channel, "CONNECT_TIMEOUT", 0.5)
    assert viz.open_viewer(cassie, "tcp://127.0.0.1:1") is None
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and out[0].startswith("meshcat: unavailable") and "without the viewer" in out[0]


def test_open_viewer_when_the_server_cannot_start(cassie, capsys, monkeypatch):
    import viz.server

    def broken(timeout=20.0):
        raise RuntimeError("the meshcat server exited with code 1")

    monkeypatch.setattr(viz.server, "start_server", broken)
    assert viz.open_viewer(cassie) is None
    out = capsys.readouterr().out.strip().splitlines()
    assert out == ["meshcat: unavailable (RuntimeError: the meshcat server exited with code 1); "
                   "running without the viewer"]


def test_server_stops_when_its_parent_is_killed():
    code = ("from viz.server import start_server; s = start_server(); "
            "print(s.proc.pid, flush=True); import time; time.sleep(60)")
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        server_pid = int(parent.stdout.readline())
    finally:
        parent.kill()
        parent.wait(10)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        try:
            os.kill(server_pid, 0)
        except ProcessLookupError:
            return
        # a zombie is gone for our purposes
        with open(f"/proc/{server_pid}/stat") as fh:
            if fh.read().split(")")[-1].split()[0] == "Z":
                return
        time.sleep(0.1)
    os.kill(server_pid, 9)
    pytest.fail("the meshcat server outlived its killed parent by 10 s")


@pytest.mark.parametrize("batch", [False, True])
def test_channel_pipelines_without_waiting(batch):
    from meshcat.commands import SetProperty
    from meshcat.path import Path

    from viz.channel import probe
    from viz.server import start_server

    server = start_server()
    try:
        web_url, batches = probe(server.zmq_url)
        assert web_url == server.web_url and batches  # a stepwise server takes batches
        channel = Channel(server.zmq_url, batch=batch)
        prefix = transform_prefix("/meshcat/x")
        for frame in range(50):
            for i in range(10):
                channel.set_transform(prefix, "/meshcat/x", shapes.translation([frame, i, 0.0]))
            assert channel.flush()
        channel.send(SetProperty("visible", False, Path(("meshcat", "x"))))
        assert channel.pending == 500
        assert channel.sync(10.0) and channel.pending == 0
        channel.close()
        # the server applied the commands in order: its scene holds the last transform and the property
        import zmq

        req = zmq.Context.instance().socket(zmq.REQ)
        req.setsockopt(zmq.LINGER, 0)
        req.connect(server.zmq_url)
        req.send(b"get_scene")
        assert req.poll(10_000)
        html = req.recv().decode()
        req.close()
        import base64
        import re

        blobs = [umsgpack.unpackb(base64.b64decode(b)) for b in re.findall(r"octet-binary;base64,([A-Za-z0-9+/=]+)", html)]
        transforms = [b for b in blobs if b.get("type") == "set_transform" and b["path"] == "/meshcat/x"]
        assert transforms and np.allclose(np.array(transforms[-1]["matrix"]).reshape(4, 4).T[:3, 3], [49, 9, 0])
        assert any(b.get("type") == "set_property" and b["value"] is False for b in blobs)
    finally:
        server.stop()


def test_batch_framing_round_trip():
    from viz.channel import pack_batch, unpack_batch

    commands = [(b"set_transform", b"/meshcat/a", b"\x00" * 5), (b"set_object", b"/m" * 40, bytes(range(256)) * 300),
                (b"delete", b"", b"")]
    assert unpack_batch(pack_batch(commands)) == commands


STOCK_SERVER = """
from meshcat.servers import zmqserver
class Bridge(zmqserver.ZMQWebSocketBridge):  # meshcat's own server, HTTP on loopback only
    def make_app(self):
        app = super().make_app()
        listen = app.listen
        app.listen = lambda port, **kw: listen(port, address="127.0.0.1", **kw)
        return app
b = Bridge()
print("zmq_url=" + b.zmq_url, flush=True)
b.run()
"""


def test_viewer_on_a_stock_meshcat_server(cassie, capsys):
    proc = subprocess.Popen([sys.executable, "-c", STOCK_SERVER], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                            text=True)
    try:
        zmq_url = proc.stdout.readline().strip().split("=", 1)[1]
        viewer = viz.open_viewer(cassie, zmq_url)
        assert viewer is not None, capsys.readouterr().out
        assert not viewer._channel.batch  # no batches: one message per command
        assert viewer.update(0.0, cassie.q_stand, com=cassie.com(cassie.q_stand), force=True)
        assert viewer.sync(10.0)
        viewer.close()
    finally:
        proc.kill()
        proc.wait(10)


@pytest.mark.parametrize("name", ["g1"])
def test_any_robot_model(name):
    import robots

    if name not in robots.known_robots():
        pytest.skip(f"robots has no {name!r} model yet")
    robot = robots.load(name)
    channel = RecordingChannel()
    viewer = Viewer(robot, channel, "http://127.0.0.1:0/static/", "tcp://127.0.0.1:0")
    drawn = {b.name for b in robot.description.bodies if b.visuals}
    assert {name.split("/")[1] for _, name in viewer._bodies} == drawn
    q = robot.q_stand
    forces = {c.name: (robot.frame_position(q, c.name), np.array([0.0, 0.0, 40.0])) for c in robot.contacts}
    assert viewer.update(0.0, q, com=robot.com(q), contact_forces=forces, force=True)


def test_path_drawn_as_floor_segments(recorded):
    viewer, channel = recorded
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    viewer.set_path(pts)
    data = channel.last("set_object", f"{ROOT}/path")
    array = data["object"]["geometries"][0]["data"]["attributes"]["position"]["array"]
    segments = np.frombuffer(array.data, dtype=np.float32).reshape(-1, 3)  # each segment's two ends
    np.testing.assert_allclose(segments, [[0, 0, 0.005], [1, 0, 0.005], [1, 0, 0.005], [1, 1, 0.005]])
    with pytest.raises(ValueError, match="path points"):
        viewer.set_path(np.array([[0.0, np.nan], [1.0, 0.0]]))
    with pytest.raises(ValueError, match="path points"):
        viewer.set_path(np.zeros((1, 2)))
