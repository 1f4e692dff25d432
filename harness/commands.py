"""What drives an episode from outside the controller: command sources and disturbances.

A command source is called once per control tick as ``command(t, dt, state)`` (``state``:
the measured :class:`backends.State`) and returns the controller's command: a walking
velocity ``(v_x, v_y, omega_z)`` in the heading frame (:class:`VelocityProfile`,
:class:`PathCommand`) or a standing COM offset ``(dz, dvz, daz)`` (:class:`ComDip`). It may
have ``t0`` (when it starts commanding), ``ends`` (its natural end times, the last one the
episode's default duration) and ``done`` (True ends the episode).

Disturbances (:class:`Disturbances`) are unknown to the controller: a pelvis force profile
applied by the engine and a bias on the velocity the stepping controller sees (E4).
The string parsers raise a ValueError naming the option and the bad entry.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

MAX_FORCE = 5000.0  # N: the largest push or drag accepted (Cassie weighs 330 N)
MAX_SPEED = 5.0  # m/s: the largest velocity command accepted
MAX_YAW_RATE = 2.0  # rad/s: the largest yaw-rate command accepted
MAX_DURATION = 1e5  # s: the longest profile, push start or push accepted (harness.cli.MAX_DURATION)
MAX_WAYPOINT = 1e3  # m: waypoints within this distance of the path's start
MAX_PATH_LENGTH = 1e4  # m: the longest path accepted
YAW_ACCEL = 1.0  # rad/s^2: rate limit of the yaw-rate command
DRAG_RAMP = 5.0  # s: a drag comes in over this time
BIAS_RAMP = 5.0  # s: the E4 velocity bias comes in over this time
#: horizontal push directions by name (a standing run's ``--push-direction``), (x, y) unit vectors
PUSH_DIRECTIONS = {"x": (1, 0), "-x": (-1, 0), "y": (0, 1), "-y": (0, -1)}


# ---------------------------------------------------------------------- parsing
def parse_profile(text: str) -> list[tuple[float, float, float, float]]:
    """``"vx:vy:seconds,..."`` or ``"vx:vy:wz:seconds,..."`` (m/s, m/s, rad/s, s; the two forms
    may be mixed, wz = 0 in the first) -> [(vx, vy, wz, duration)]; ValueError names a bad entry."""
    if not text.strip():
        raise ValueError("--profile is empty: expected vx:vy:seconds or vx:vy:wz:seconds entries")
    out = []
    for item in text.split(","):
        parts = item.split(":")
        try:
            if len(parts) not in (3, 4):
                raise ValueError
            values = [float(x) for x in parts]
        except ValueError:
            raise ValueError(f"bad profile entry {item!r} (--profile): expected vx:vy:seconds or vx:vy:wz:seconds") \
                from None
        vx, vy, wz, dur = values if len(values) == 4 else (values[0], values[1], 0.0, values[2])
        if not all(np.isfinite([vx, vy, wz, dur])):
            raise ValueError(f"bad profile entry {item!r} (--profile): values must be finite")
        if not 0 < dur <= MAX_DURATION:
            raise ValueError(f"bad profile entry {item!r} (--profile): duration must be in (0, {MAX_DURATION:g}] s")
        if max(abs(vx), abs(vy)) > MAX_SPEED:
            raise ValueError(f"bad profile entry {item!r} (--profile): |velocity| must be <= {MAX_SPEED:g} m/s")
        if abs(wz) > MAX_YAW_RATE:
            raise ValueError(f"bad profile entry {item!r} (--profile): |wz| must be <= {MAX_YAW_RATE:g} rad/s")
        out.append((vx, vy, wz, dur))
    total = sum(p[3] for p in out)
    if total > MAX_DURATION:
        raise ValueError(f"--profile lasts {total:g} s in all; at most {MAX_DURATION:g} s")
    return out


def parse_pushes(text: str) -> list[tuple[float, float, float, float]]:
    """``"Fx:Fy:start:seconds,..."`` -> [(Fx, Fy, start, duration)] (N, s); ValueError names a bad entry."""
    if not text.strip():
        raise ValueError("--push is empty: expected Fx:Fy:start:seconds,...")
    out = []
    for item in text.split(","):
        try:
            fx, fy, t0, dur = (float(x) for x in item.split(":"))
        except ValueError:
            raise ValueError(f"bad --push {item!r}: expected Fx:Fy:start:seconds") from None
        if (not all(np.isfinite([fx, fy, t0, dur])) or not 0 <= t0 <= MAX_DURATION or not 0 < dur <= MAX_DURATION
                or max(abs(fx), abs(fy)) > MAX_FORCE):
            raise ValueError(f"bad --push {item!r}: forces finite and within +-{MAX_FORCE:g} N, start in "
                             f"[0, {MAX_DURATION:g}] s, duration in (0, {MAX_DURATION:g}] s")
        out.append((fx, fy, t0, dur))
    return out


def parse_drag(text: str) -> tuple[float, float]:
    """``"Fx:Fy"`` -> (Fx, Fy) N; ValueError names a bad value."""
    try:
        fx, fy = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"bad --drag {text!r}: expected Fx:Fy (N)") from None
    if not np.isfinite([fx, fy]).all() or max(abs(fx), abs(fy)) > MAX_FORCE:
        raise ValueError(f"bad --drag {text!r}: forces must be finite and within +-{MAX_FORCE:g} N")
    return fx, fy


def load_waypoints(text: str) -> np.ndarray:
    """``square``, ``figure8`` or a CSV file of ``x,y`` lines (m; a header line is allowed) ->
    (n, 2) waypoints; ValueError names what is wrong."""
    import planners

    if text == "square":
        return planners.square_path(2.0).points
    if text == "figure8":
        return planners.figure_eight_path(1.0).points
    if not os.path.isfile(text):
        raise ValueError(f"--path {text!r}: not 'square', 'figure8' or a CSV file of x,y waypoints")
    rows = []
    with open(text) as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.split(",")
            try:
                x, y = (float(v) for v in parts[:2]) if len(parts) >= 2 else (None, None)
            except ValueError:
                if not rows and n == 1:  # a header
                    continue
                raise ValueError(f"--path {text}: line {n} {line!r} is not x,y (m)") from None
            if x is None:
                raise ValueError(f"--path {text}: line {n} {line!r} is not x,y (m)")
            rows.append((x, y))
    pts = np.array(rows, dtype=float).reshape(-1, 2)
    if not np.isfinite(pts).all():
        raise ValueError(f"--path {text}: waypoints must be finite numbers (m)")
    far = np.abs(pts - pts[:1]).max(initial=0.0)
    if far > MAX_WAYPOINT:
        raise ValueError(f"--path {text}: waypoints must lie within {MAX_WAYPOINT:g} m of the first one, "
                         f"one is {far:g} m away")
    path = planners.Path(pts)  # raises on < 2 points, non-finite or repeated waypoints
    if path.length > MAX_PATH_LENGTH:
        raise ValueError(f"--path {text}: the path is {path.length:g} m long; at most {MAX_PATH_LENGTH:g} m")
    return pts


# ---------------------------------------------------------------------- disturbances
def pelvis_force(drag: tuple[float, float] | None, pushes: list, ramp_start: float):
    """The pelvis force profile ``t -> (3,)`` N: a drag ramped in over 5 s from ``ramp_start``
    plus push pulses ``(Fx, Fy, start, seconds)`` (None: no force)."""
    import backends

    parts = []
    if drag is not None and any(drag):
        parts.append(backends.ramp([drag[0], drag[1], 0.0], DRAG_RAMP, start=ramp_start))
    parts += [backends.pulse([fx, fy, 0.0], t0, dur) for fx, fy, t0, dur in pushes]
    if not parts:
        return None
    if len(parts) == 1:
        return parts[0]
    return lambda t: sum(f(t) for f in parts)


class VelocityBiasRamp:
    """The E4 bias ``t -> (2,)`` (heading frame, m/s) on the velocity the stepping controller
    sees: ``forward`` m/s, ramped in linearly over ``ramp`` s from ``start``."""

    def __init__(self, forward: float, start: float, ramp: float = BIAS_RAMP) -> None:
        self.forward, self.start, self.ramp = forward, start, ramp

    def __call__(self, t: float) -> np.ndarray:
        return np.array([self.forward * min(max((t - self.start) / self.ramp, 0.0), 1.0), 0.0])


@dataclass
class Disturbances:
    """What the episode does to the robot that its controller does not know.

    Attributes:
        pelvis_force: ``t -> (3,)`` world force on the pelvis, N (None: none); the engine
            applies it (``backend.set_external_force``).
        velocity_bias: ``t -> (2,)`` bias on the S2S velocity, m/s (None: none); it enters
            the controller's ``update`` as its ``velocity_bias``.
    """

    pelvis_force: Callable[[float], np.ndarray] | None = None
    velocity_bias: Callable[[float], np.ndarray] | None = None


# ---------------------------------------------------------------------- command sources
class VelocityProfile:
    """Plateaus of commanded ``(vx, vy, wz)`` after ``t0``, changed at a limited rate (``rate``
    m/s^2 for the velocities, ``yaw_rate`` rad/s^2 for wz).

    ``plateaus``: ``(vx, vy, wz, seconds)`` entries (``(vx, vy, seconds)`` ones mean wz = 0).
    """

    def __init__(self, plateaus: list[tuple], t0: float, rate: float, yaw_rate: float = YAW_ACCEL) -> None:
        self.plateaus = [tuple(p) if len(p) == 4 else (p[0], p[1], 0.0, p[2]) for p in plateaus]
        self.t0, self.rate, self.yaw_rate = t0, rate, yaw_rate
        self.ends = t0 + np.cumsum([p[3] for p in self.plateaus])
        self.cmd = np.zeros(3)
        self._limits: tuple | None = None  # (dt, limit (3,), -limit (3,)) of the last dt
        self._k = -1                        # the plateau of the last tick (its end: self._until)
        self._from = self._until = -np.inf

    def target(self, t: float) -> np.ndarray:
        if t < self.t0:
            return np.zeros(3)
        k = min(int(np.searchsorted(self.ends, t, side="right")), len(self.plateaus) - 1)
        return np.array(self.plateaus[k][:3])

    def _target(self, t: float) -> np.ndarray:
        """:meth:`target` (not a copy), looked up again only when ``t`` leaves the last plateau."""
        if t < self.t0:
            return np.zeros(3)
        if self._k < 0 or not self._from <= t < self._until:
            k = min(int(np.searchsorted(self.ends, t, side="right")), len(self.plateaus) - 1)
            self._k, self._target_k = k, np.array(self.plateaus[k][:3])
            self._from = self.ends[k - 1] if k > 0 else self.t0
            self._until = self.ends[k] if k < len(self.plateaus) - 1 else np.inf
        return self._target_k

    def __call__(self, t: float, dt: float, state=None) -> np.ndarray:
        """The command (3,) at ``t``, ``dt`` after the last call (``state``: unused here; a path
        follower reads the robot's pose from it)."""
        lim = self._limits
        if lim is None or lim[0] != dt:
            limit = np.array([self.rate, self.rate, self.yaw_rate]) * dt
            lim = self._limits = (dt, limit, -limit)
        # np.clip(x, -limit, limit), as two ufuncs (the same figures, less overhead)
        step = np.subtract(self._target(t), self.cmd)
        np.maximum(step, lim[2], out=step)
        np.minimum(step, lim[1], out=step)
        self.cmd += step
        return self.cmd.copy()


class PathCommand:
    """Pure pursuit of a path laid out from the start pose: the velocity command of a walk.

    Before ``t0`` (settle and launch) it commands zero; from then on the follower's
    ``(v_x, 0, omega_z)``; ``done`` once the path is finished and the robot has stood for
    ``settle_after`` s. The follower sees the base pose averaged over ``smoothing`` s (one
    walking period, two steps): the pelvis sways +-5 cm sideways and +-3 deg in yaw within
    each period, and pursuit of the raw pose turns that sway into a yaw-rate command that
    swings +-0.3 rad/s on a straight.

    Args:
        waypoints: (n, 2) path points relative to its first one, m (its first segment is
            laid along the base heading).
        closed: the path returns to its first point.
        config: the follower's :class:`planners.PurePursuitConfig`.
        t0: start of the following, s.
        time_limit: the episode ends at ``t0 + time_limit`` (``ends``).
        on_layout: ``on_layout(path)`` once the path is laid out (e.g. to draw it).
    """

    def __init__(self, waypoints: np.ndarray, closed: bool, config, t0: float, time_limit: float,
                 settle_after: float = 1.0, smoothing: float = 0.52,
                 on_layout: Callable | None = None) -> None:
        from robots.spatial import base_yaw

        self.waypoints, self.closed, self.config = waypoints, closed, config
        self.t0, self.ends = t0, np.array([t0 + time_limit])
        self.settle_after = settle_after
        self.follower = None
        self.path = None
        self.t_finished: float | None = None
        self.done = False
        self.on_layout = on_layout
        self._base_yaw = base_yaw
        self.smoothing = smoothing
        self._poses: deque = deque()
        self._yaw = None  # unwrapped yaw

    def _lay_out(self, pose: np.ndarray) -> None:
        import planners

        pts = self.waypoints - self.waypoints[0]
        c, s = np.cos(pose[2]), np.sin(pose[2])
        world = pts @ np.array([[c, s], [-s, c]]) + pose[:2]
        self.path = planners.Path(world, closed=self.closed)
        self.follower = planners.PurePursuit(self.path, self.config)
        if self.on_layout is not None:
            self.on_layout(self.path)

    def __call__(self, t: float, dt: float, state) -> np.ndarray:
        q = state.q
        yaw = self._base_yaw(q)
        self._yaw = yaw if self._yaw is None else self._yaw + float(np.angle(np.exp(1j * (yaw - self._yaw))))
        pose = np.array([q[0], q[1], self._yaw])
        if self.path is None:
            self._lay_out(pose)
        if t < self.t0:
            return np.zeros(3)
        self._poses.append(pose)
        while len(self._poses) > 1 and len(self._poses) * dt > self.smoothing:
            self._poses.popleft()
        cmd = self.follower.command(np.mean(self._poses, axis=0), dt)
        if self.follower.finished and self.t_finished is None:
            self.t_finished = t
        if self.t_finished is not None and t - self.t_finished > self.settle_after:
            self.done = True
        return cmd


class ComDip:
    """The standing command ``(dz, dvz, daz)``: the COM down by ``depth`` m and back up, a
    cosine over ``period`` s from ``start`` (zero outside; ``depth = 0``: always zero)."""

    def __init__(self, start: float, depth: float, period: float = 4.0) -> None:
        self.start, self.depth, self.period = start, depth, period

    def __call__(self, t: float, dt: float = 0.0, state=None) -> tuple[float, float, float]:
        depth, period = self.depth, self.period
        if depth == 0.0 or not self.start <= t <= self.start + period:
            return 0.0, 0.0, 0.0
        w = 2 * np.pi / period
        s = t - self.start
        return -depth / 2 * (1 - np.cos(w * s)), -depth / 2 * w * np.sin(w * s), -depth / 2 * w**2 * np.cos(w * s)
