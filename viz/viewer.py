"""The live meshcat viewer: robot meshes at q, plus the planner's and controller's internals.

Scene tree (all under :data:`ROOT`)::

    robot/<body>/<k>         visual k of a body (mesh, box, sphere, cylinder); loaded once,
                             only robot/<body> transforms are sent per frame
    floor/{slab, grid}       the floor (tilted by :meth:`Viewer.set_floor`)
    com, swing_ref, target_foothold, footholds/<i>, predicted/{point, velocity},
    contact_forces/<name>, external_force       the markers of :meth:`Viewer.update`

Points sent are world coordinates; :data:`ROOT` itself carries the view offset (see
:meth:`Viewer.set_camera`).

A marker left out of an :meth:`Viewer.update` call is hidden until it is given again.
Drawing is throttled on wall-clock time, and commands go through a pipelined
:class:`~viz.channel.Channel`: a frame costs the caller a forward kinematics pass and the
packing of ~40 small messages (see ``benchmarks/bench_viz.py``), never a wait on the server.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence

import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.commands import SetObject, SetProperty
from meshcat.path import Path

from . import shapes
from .channel import Channel, transform_prefix

log = logging.getLogger(__name__)

ROOT = "/meshcat/stepwise"
#: Skip frames while more commands than this are unanswered (the server lags or is gone).
MAX_PENDING = 400
#: At most this many of the latest footholds are drawn.
MAX_FOOTHOLDS = 24

COLORS = {
    "com": 0xFF8C00, "footholds": 0x1F77B4, "target_foothold": 0x2CA02C, "swing_ref": 0xE377C2,
    "predicted": 0x9467BD, "contact_forces": 0x17BECF, "external_force": 0xFF1010, "floor": 0xB0B0B0,
    "grid": 0x505050, "path": 0xD62728,
}
#: Half the side of the square floor, m.
FLOOR_HALF_SIZE = 25.0
#: With ``follow``, the view centre is this far below the base, m ...
FOLLOW_BELOW_BASE = 0.4
#: ... and moves when the base has moved more than this, m.
FOLLOW_DEADBAND = 0.02
#: The floor grid: lines every GRID_SPACING m over +-GRID_HALF_SIZE m around the robot.
GRID_SPACING = 0.5
GRID_HALF_SIZE = 8.0

Point = np.ndarray  # (3,)


_MESH_LOADERS = {"stl": mg.StlMeshGeometry.from_file, "obj": mg.ObjMeshGeometry.from_file,
                 "dae": mg.DaeMeshGeometry.from_file}


def _geometry_object(geom) -> mg.Geometry | None:
    """meshcat geometry of a :class:`robots.description.Geometry`, None if unsupported."""
    if geom.kind == "mesh" and geom.mesh:
        loader = _MESH_LOADERS.get(geom.mesh.lower().rsplit(".", 1)[-1])
        if loader is None:
            log.warning("viz: skipping mesh %s (STL, OBJ and DAE are supported)", geom.mesh)
            return None
        return loader(geom.mesh)
    size = np.asarray(geom.size if geom.size is not None else [], dtype=float)
    if geom.kind == "box" and size.size == 3:
        return mg.Box(size.tolist())
    if geom.kind == "sphere" and size.size >= 1:
        return mg.Sphere(float(size[0]))
    if geom.kind == "cylinder" and size.size >= 2:
        return mg.Cylinder(float(size[1]), float(size[0]))
    log.warning("viz: skipping visual of kind %r with size %s", geom.kind, size)
    return None


def _path_of(path: str) -> Path:
    """meshcat Path of ``"/a/b/c"``."""
    return Path(tuple(p for p in path.split("/") if p))


# meshcat cylinders stand along y; description cylinders along z.
_Y_TO_Z = np.array([[1.0, 0, 0, 0], [0, 0, -1.0, 0], [0, 1.0, 0, 0], [0, 0, 0, 1.0]])


class Viewer:
    """A robot drawn in a meshcat server, updated at most ``rate_hz`` times per wall-clock second.

    Make one with :func:`viz.open_viewer`.

    Attributes:
        robot: the :class:`robots.RobotModel` drawn.
        web_url: the page to open in a browser.
        zmq_url: the server's ZMQ address (another process can draw there with ``--viz ZMQ_URL``).
        rate_hz: maximum drawing rate (wall clock).
        force_scale: arrow length per newton of force, m/N.
        velocity_scale: arrow length per m/s of predicted COM velocity, m/(m/s).
        follow: keep the view centred on the robot base (see :meth:`set_camera`).
        frames: frames drawn; ``skipped``: frames dropped (server lagging, or q not finite).
        t: simulation time of the last frame drawn, s.
    """

    def __init__(self, robot, channel: Channel, web_url: str, zmq_url: str, rate_hz: float = 30.0,
                 server=None) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.robot = robot
        self.web_url = web_url
        self.zmq_url = zmq_url
        self.rate_hz = float(rate_hz)
        self.force_scale = 0.002
        self.velocity_scale = 0.25
        self.follow = True
        self.frames = 0
        self.skipped = 0
        self.t = float("nan")
        self._channel = channel
        self._server = server
        self._model = robot.model
        self._data = robot.model.createData()  # never the controller's robot.data
        self._last_draw = -np.inf
        self._visible: dict[str, bool] = {}
        self._targets: dict[str, tuple[bytes, bytes]] = {}  # name -> (msgpack prefix, path)
        self._created: set[str] = set()
        self._lagging = False
        self._warned_nan = False
        self._closed = False
        self._bodies: list[tuple[int, str]] = []
        self._arrow_radius: dict[str, float] = {}
        self._force_arrows: dict[str, str] = {}
        self._placed: dict[str, tuple] = {}  # marker -> the inputs it was last placed from
        self._arrow_ok: dict[str, bool] = {}  # arrow -> long enough to draw
        self._load_robot()
        self._create_markers()
        self._view_target = np.zeros(3)
        self._floor_rotation = np.eye(3)
        self._grid_offset: np.ndarray | None = None
        self.set_floor()
        self.set_camera()

    # ================================================================ scene setup
    def _path(self, name: str) -> str:
        return f"{ROOT}/{name}"

    def _set_object(self, name: str, geometry, color: int, opacity: float = 1.0) -> None:
        material = mg.MeshPhongMaterial(color=color, opacity=opacity, transparent=opacity < 1.0)
        self._channel.send(SetObject(geometry, material, _path_of(self._path(name))))
        self._created.add(name)

    def _set_transform(self, name: str, matrix: np.ndarray, absolute: bool = False) -> None:
        """Send the transform of ``ROOT/name`` (or of the path ``name`` itself if ``absolute``)."""
        target = self._targets.get(name)
        if target is None:
            path = name if absolute else self._path(name)
            target = self._targets[name] = (transform_prefix(path), path.encode())
        self._channel.set_transform(target[0], target[1], matrix)

    def _set_visible(self, name: str, visible: bool) -> None:
        if self._visible.get(name) != visible:
            self._channel.send(SetProperty("visible", bool(visible), _path_of(self._path(name))))
            self._visible[name] = visible

    def _load_robot(self) -> None:
        """Send every visual of the description once; remember the body frames to move."""
        meshes: dict[str, mg.Geometry] = {}
        nframes = len(self._model.frames)
        for body in self.robot.description.bodies:
            if not body.visuals:
                continue
            fid = self._model.getFrameId(body.name)
            if fid >= nframes:
                log.warning("viz: robot %s has no frame %r; its visuals are not drawn", self.robot.name, body.name)
                continue
            for k, geom in enumerate(body.visuals):
                if geom.kind == "mesh" and geom.mesh in meshes:
                    obj = meshes[geom.mesh]
                else:
                    obj = _geometry_object(geom)
                    if obj is None:
                        continue
                    if geom.kind == "mesh":
                        meshes[geom.mesh] = obj
                rgba = np.asarray(geom.rgba, dtype=float)
                name = f"robot/{body.name}/{k}"
                self._set_object(name, obj, shapes.rgb_int(rgba), float(rgba[3]) if rgba.size > 3 else 1.0)
                placement = np.asarray(geom.placement, dtype=float)
                self._set_transform(name, placement @ _Y_TO_Z if geom.kind == "cylinder" else placement)
            self._bodies.append((fid, f"robot/{body.name}"))
        log.info("viz: %s: %d bodies, %d mesh files", self.robot.name, len(self._bodies), len(meshes))

    def _create_markers(self) -> None:
        self._set_object("com", mg.Sphere(0.035), COLORS["com"])
        self._set_object("swing_ref", mg.Sphere(0.02), COLORS["swing_ref"])
        self._set_object("target_foothold", mg.Cylinder(0.006, 0.06), COLORS["target_foothold"], 0.8)
        self._set_object("predicted/point", mg.Sphere(0.03), COLORS["predicted"], 0.8)
        self._make_arrow("predicted/velocity", COLORS["predicted"], 0.008)
        self._make_arrow("external_force", COLORS["external_force"], 0.012)
        for name in ("com", "swing_ref", "target_foothold", "predicted"):
            self._set_visible(name, False)

    def _make_arrow(self, name: str, color: int, radius: float) -> None:
        self._arrow_radius[name] = radius
        self._set_object(f"{name}/shaft", mg.Cylinder(1.0, radius), color)
        self._set_object(f"{name}/head", mg.Cylinder(self._head_length(radius), radiusTop=0.0,
                                                     radiusBottom=2.5 * radius), color)
        self._set_visible(name, False)

    @staticmethod
    def _head_length(radius: float) -> float:
        return 6.0 * radius

    def set_floor(self, slope: float = 0.0, axis: str = "y") -> None:
        """Draw the floor inclined by ``slope`` rad about the world ``axis`` ("x" or "y") through the origin.

        Same convention as ``backends.SimConfig.slope``. The floor is a slab with a 0.5 m grid
        that is re-centred under the robot as it moves (meshcat's own grid and axes are
        hidden: they do not move with the view, see :meth:`set_camera`). The grid is made of
        0.5 m segments: SwiftShader drops whole lines that pass behind the camera.
        """
        rot = shapes.floor_rotation(float(slope), axis)
        if "floor/slab" not in self._created:
            thickness, half = 0.02, FLOOR_HALF_SIZE
            self._set_object("floor/slab", mg.Box([2 * half, 2 * half, thickness]), COLORS["floor"])
            self._set_transform("floor/slab", shapes.translation([0.0, 0.0, -thickness / 2 - 2e-3]))
            vertices = shapes.grid_segments(GRID_HALF_SIZE, GRID_SPACING).astype(np.float32).T
            grid = mg.LineSegments(mg.PointsGeometry(vertices), mg.LineBasicMaterial(color=COLORS["grid"]))
            self._channel.send(SetObject(grid, path=_path_of(self._path("floor/grid"))))
            self._created.add("floor/grid")
            for name in ("Grid", "Axes"):
                self._channel.send(SetProperty("visible", False, Path((name,))))
        pose = np.eye(4)
        pose[:3, :3] = rot
        self._set_transform("floor", pose)
        self._floor_rotation = rot
        self._grid_offset = None
        self._move_grid(self._view_target)
        self._channel.flush()

    def set_path(self, points: np.ndarray, height: float = 0.005) -> None:
        """Draw a path on the floor: ``points`` (n, 2) world x-y (m), joined in order, ``height`` m
        above z = 0 (short segments, as the grid: see :meth:`set_floor`)."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f"path points must be a finite (n >= 2, 2) array, got shape {pts.shape}")
        seg = np.repeat(pts, 2, axis=0)[1:-1]  # (2 (n - 1), 2): each segment's two ends
        vertices = np.column_stack([seg, np.full(len(seg), height)]).astype(np.float32).T
        line = mg.LineSegments(mg.PointsGeometry(vertices), mg.LineBasicMaterial(color=COLORS["path"]))
        self._channel.send(SetObject(line, path=_path_of(self._path("path"))))
        self._created.add("path")
        self._channel.flush()

    def _move_grid(self, point: np.ndarray) -> None:
        """Re-centre the (finite) grid on the lattice node nearest to ``point`` (3,) projected on the floor."""
        local = self._floor_rotation.T @ np.asarray(point, dtype=float)
        offset = np.round(local[:2] / GRID_SPACING) * GRID_SPACING
        if self._grid_offset is None or np.any(offset != self._grid_offset):
            self._grid_offset = offset
            self._set_transform("floor/grid", shapes.translation([offset[0], offset[1], 0.0]))

    def set_camera(self, offset: Sequence[float] = (1.3, 0.95, 0.3), target: Sequence[float] | None = None) -> None:
        """Look at ``target`` (3,) (world, m) from ``target + offset``.

        ``target`` defaults to a point 0.4 m below the standing base; with :attr:`follow` it
        then moves with the base. meshcat 0.3.2's camera always looks at the scene origin,
        so the view is moved by translating the whole stepwise scene (:data:`ROOT`) by
        ``-target``; the user can still orbit and zoom in the browser.
        """
        if target is None:
            target = np.asarray(self.robot.q_stand[:3], dtype=float) - [0.0, 0.0, FOLLOW_BELOW_BASE]
            target[:2] = 0.0
        self._view_target = np.asarray(target, dtype=float).copy()
        dx, dy, dz = (float(v) for v in offset)
        # the camera sits in meshcat's y-up "rotated" frame: world (x, y, z) = local (x, -z, y)
        self._channel.send(SetProperty("position", [dx, dz, -dy], Path(("Cameras", "default", "rotated", "<object>"))))
        self._look_at(self._view_target)
        self._channel.flush()

    def _look_at(self, target: np.ndarray) -> None:
        self._set_transform(ROOT, shapes.translation(-np.asarray(target, dtype=float)), absolute=True)
        self._view_target = np.asarray(target, dtype=float).copy()

    def sync(self, timeout: float = 10.0) -> bool:
        """Wait until the server has taken every command sent so far."""
        return self._channel.sync(timeout)

    # ================================================================ per frame
    def update(self, t: float, q: np.ndarray, *, com: Point | None = None,
               footholds: Sequence[Point] | None = None, target_foothold: Point | None = None,
               swing_ref: Point | None = None, predicted_state: np.ndarray | None = None,
               contact_forces: Mapping[str, tuple[Point, Point]] | None = None,
               external_force: tuple[Point, Point] | None = None, force: bool = False) -> bool:
        """Draw the robot at ``q`` and the given markers, unless the last frame is too recent.

        Returns at once (False) when called less than ``1 / rate_hz`` wall-clock seconds after
        the last frame (unless ``force``), while the server lags, or when ``q`` is not finite. All points are world
        coordinates, m; forces N.

        Args:
            t: simulation time, s.
            q: (nq,) configuration ``[x y z qx qy qz qw, joints]``.
            com: (3,) centre of mass (sphere).
            footholds: actual footholds, (3,) each (discs; the last :data:`MAX_FOOTHOLDS`).
            target_foothold: (3,) planned foothold of the swing foot (green disc).
            swing_ref: (3,) swing-foot reference point (pink sphere).
            predicted_state: S2S predicted pre-impact COM state: (3,) position, or (6,)
                ``[position, velocity]`` (red sphere and velocity arrow of :attr:`velocity_scale`).
            contact_forces: name -> ``(point (3,), force (3,))`` (cyan arrows, :attr:`force_scale`).
            external_force: ``(point (3,), force (3,))`` (red arrow).
            force: draw even if the last frame is recent.

        Returns:
            True if the frame was sent.
        """
        now = time.perf_counter()
        if self._closed or (not force and now - self._last_draw < 1.0 / self.rate_hz):
            return False
        if self._channel.drain() > MAX_PENDING:
            self.skipped += 1
            if not self._lagging:
                log.warning("viz: meshcat server at %s is not keeping up; dropping frames", self.zmq_url)
                self._lagging = True
            return False
        self._lagging = False
        self._last_draw = now
        q = np.asarray(q, dtype=float)
        if q.shape != (self._model.nq,):
            raise ValueError(f"q must have shape ({self._model.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            self.skipped += 1
            if not self._warned_nan:
                log.warning("viz: q is not finite at t = %g s; such frames are not drawn", t)
                self._warned_nan = True
            return False
        try:
            pin.framesForwardKinematics(self._model, self._data, q)
            oMf = self._data.oMf
            for fid, name in self._bodies:
                self._set_transform(name, oMf[fid].homogeneous)
            self._point("com", com)
            self._point("swing_ref", swing_ref)
            self._disc("target_foothold", target_foothold)
            self._footholds(footholds)
            self._predicted(predicted_state)
            self._forces(contact_forces)
            self._arrow("external_force", None if external_force is None else external_force[0],
                        None if external_force is None else self.force_scale * np.asarray(external_force[1], dtype=float))
            if self.follow:
                target = q[:3] - [0.0, 0.0, FOLLOW_BELOW_BASE]
                if np.all(np.isfinite(target)) and np.linalg.norm(target - self._view_target) > FOLLOW_DEADBAND:
                    self._look_at(target)
                    self._move_grid(target)
            self._channel.flush()
        except Exception:
            self._channel.discard()
            self._visible.clear()  # some visibility changes and placements were never sent
            self._placed.clear()
            raise
        self.t = float(t)
        self.frames += 1
        return True

    def _unchanged(self, name: str, *values: np.ndarray) -> bool:
        """True if ``name`` was last placed from the same ``values``; else remember them."""
        key = tuple(float(x) for v in values for x in np.asarray(v).reshape(-1))
        if self._placed.get(name) == key:
            return True
        self._placed[name] = key
        return False

    def _point(self, name: str, p: Point | None) -> None:
        if p is None or not np.all(np.isfinite(p)):
            self._set_visible(name, False)
            return
        p = np.asarray(p, dtype=float)[:3]
        if not self._unchanged(name, p):
            self._set_transform(name, shapes.translation(p))
        self._set_visible(name, True)

    def _disc(self, name: str, p: Point | None) -> None:
        if p is None or not np.all(np.isfinite(p)):
            self._set_visible(name, False)
            return
        p = np.asarray(p, dtype=float)[:3]
        if not self._unchanged(name, p):
            pose = _Y_TO_Z.copy()
            pose[:3, 3] = p
            self._set_transform(name, pose)
        self._set_visible(name, True)

    def _footholds(self, points: Sequence[Point] | None) -> None:
        points = [] if points is None else [np.asarray(p, dtype=float) for p in points][-MAX_FOOTHOLDS:]
        for i, p in enumerate(points):
            name = f"footholds/{i}"
            if name not in self._created:
                self._set_object(name, mg.Cylinder(0.005, 0.045), COLORS["footholds"], 0.9)
            self._disc(name, p)
        i = len(points)
        while f"footholds/{i}" in self._created:
            self._set_visible(f"footholds/{i}", False)
            i += 1

    def _predicted(self, state: np.ndarray | None) -> None:
        if state is None:
            self._set_visible("predicted", False)
            return
        state = np.asarray(state, dtype=float).reshape(-1)
        if state.size not in (3, 6) or not np.all(np.isfinite(state)):
            self._set_visible("predicted", False)
            return
        self._set_visible("predicted", True)
        self._point("predicted/point", state[:3])
        velocity = state[3:] * self.velocity_scale if state.size == 6 else None
        self._arrow("predicted/velocity", state[:3], velocity)

    def _forces(self, forces: Mapping[str, tuple[Point, Point]] | None) -> None:
        forces = forces or {}
        for name, (point, f) in forces.items():
            key = self._force_arrows.get(name)
            if key is None:
                key = self._force_arrows[name] = f"contact_forces/{name}"
                self._make_arrow(key, COLORS["contact_forces"], 0.008)
            self._arrow(key, point, self.force_scale * np.asarray(f, dtype=float))
        if len(forces) != len(self._force_arrows):
            for name, key in self._force_arrows.items():
                if name not in forces:
                    self._set_visible(key, False)

    def _arrow(self, name: str, start: Point | None, vector: np.ndarray | None) -> None:
        if start is None or vector is None:
            self._set_visible(name, False)
            return
        if not self._unchanged(name, start, vector):
            placed = shapes.arrow_transforms(np.asarray(start, dtype=float), vector,
                                             self._head_length(self._arrow_radius[name]))
            self._arrow_ok[name] = placed is not None
            if placed is not None:
                self._set_transform(f"{name}/shaft", placed[0])
                self._set_transform(f"{name}/head", placed[1])
        self._set_visible(name, self._arrow_ok[name])

    # ================================================================ teardown
    def close(self) -> None:
        """Flush the last commands, disconnect, and stop the server if this viewer started it."""
        if self._closed:
            return
        self._closed = True
        self._channel.sync(timeout=2.0)
        self._channel.close()
        if self._server is not None:
            self._server.stop()
        log.info("viz: closed (%d frames drawn, %d dropped)", self.frames, self.skipped)

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
