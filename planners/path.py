"""Paths on the floor and a pure-pursuit command generator that walks them.

A :class:`Path` is a polyline of waypoints ``(n, 2)`` in the world x-y plane (m). The
:class:`PurePursuit` follower turns the robot's planar pose ``(x, y, yaw)`` into a velocity
command ``(v_x, v_y, omega_z)`` in the robot's heading frame, the command the walking
controller takes:

    target  = the point of the path ``lookahead`` ahead of the robot's projection on it
    alpha   = bearing of the target in the heading frame
    omega_z = clip(2 v sin(alpha) / lookahead, +-omega_max)         (pure pursuit curvature)
    v_x     = v_max * max(cos(alpha), 0) ** 2 * max(cos(alpha_far), 0) ** 2,
              then slowed near the end of the path

with ``alpha_far`` the bearing of the point a braking distance ``v_max^2 / (2 accel)`` plus
``v_max * response_time`` (the walking robot's lag behind its command) beyond the target, so the robot slows down before a sharp corner and turns there (in place
when ``|alpha| > turn_in_place``) instead of cutting it. A legged robot can also step
sideways, and its walking direction is not exactly its heading (a biped turning crabs a few
degrees), so the follower also commands

    v_y = clip(-lateral_gain * e, +-vy_max),   e = the path's nearest point to the robot,
                                                   robot minus point, along the heading's left Commands are rate limited (``accel``, ``yaw_accel``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import _validation as check


class Path:
    """A polyline path.

    Args:
        waypoints: (n, 2) x-y points (m), n >= 2, no two consecutive ones equal.
        closed: the path returns from the last waypoint to the first.
    """

    def __init__(self, waypoints: np.ndarray, closed: bool = False) -> None:
        pts = np.asarray(waypoints, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError(f"waypoints must be an (n >= 2, 2) array of x, y, got shape {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("waypoints must be finite")
        if closed and np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        if closed:
            pts = np.vstack([pts, pts[:1]])
        seg = np.diff(pts, axis=0)
        length = np.linalg.norm(seg, axis=1)
        if np.any(length < 1e-9):
            i = int(np.argmin(length))
            raise ValueError(f"waypoints {i} and {i + 1} coincide at {pts[i].tolist()}")
        self.points = pts
        self.closed = closed
        self._seg = seg
        self._len = length
        self._s = np.concatenate([[0.0], np.cumsum(length)])  # arc length at each waypoint

    @property
    def length(self) -> float:
        """Total length (m)."""
        return float(self._s[-1])

    def project(self, p: np.ndarray, s_min: float = 0.0, s_max: float | None = None) -> tuple[float, float]:
        """(arc length, distance) of the point of the path nearest ``p`` (2,), searched over
        arc lengths in ``[s_min, s_max]`` (so a path that crosses itself is followed in order)."""
        p = np.asarray(p, float)[:2]
        s_max = self.length if s_max is None else s_max
        start = self._s[:-1]
        # per segment: the nearest point's parameter, kept inside the part of the segment in the window
        lo = np.clip((s_min - start) / self._len, 0.0, 1.0)
        hi = np.clip((s_max - start) / self._len, 0.0, 1.0)
        t = np.einsum("ij,ij->i", p - self.points[:-1], self._seg) / self._len**2
        t = np.minimum(np.maximum(t, lo), hi)
        d = np.linalg.norm(self.points[:-1] + t[:, None] * self._seg - p, axis=1)
        d[hi <= lo] = np.inf  # segments outside the window (a point window: the segment holding it)
        if not np.isfinite(d).any():
            s = min(max(float(s_min), 0.0), self.length)
            return s, float(np.linalg.norm(self.point(s) - p))
        i = int(np.argmin(d))
        return float(start[i] + t[i] * self._len[i]), float(d[i])

    def point(self, s: float) -> np.ndarray:
        """(2,) the point at arc length ``s`` (clipped to the path)."""
        s = min(max(float(s), 0.0), self.length)
        i = min(int(np.searchsorted(self._s, s, side="right")) - 1, len(self._len) - 1)
        return self.points[i] + (s - self._s[i]) / self._len[i] * self._seg[i]

    def cross_track(self, track: np.ndarray) -> np.ndarray:
        """(m,) distance of each point of ``track`` (m, 2) to the path (nearest point anywhere)."""
        track = np.asarray(track, float)[:, :2]
        a, seg, l2 = self.points[:-1], self._seg, self._len**2
        rel = track[:, None, :] - a[None]
        t = np.clip(np.einsum("mij,ij->mi", rel, seg) / l2, 0.0, 1.0)
        near = a[None] + t[..., None] * seg[None]
        return np.min(np.linalg.norm(track[:, None, :] - near, axis=2), axis=1)


def square_path(side: float = 2.0) -> Path:
    """A closed square of ``side`` (m), counter-clockwise, starting at the origin heading +x."""
    side = check.positive(side, "side")
    return Path(np.array([[0.0, 0.0], [side, 0.0], [side, side], [0.0, side]]), closed=True)


def figure_eight_path(lobe: float = 1.0, points_per_lobe: int = 48) -> Path:
    """A figure of eight of two circular lobes of diameter ``lobe`` (m), through the origin
    heading +x: the left lobe counter-clockwise, then the right lobe clockwise."""
    lobe = check.positive(lobe, "lobe")
    r = lobe / 2
    a = np.linspace(0.0, 2 * np.pi, points_per_lobe, endpoint=False)
    left = np.stack([r * np.sin(a), r - r * np.cos(a)], axis=1)  # centre (0, r), CCW from the origin
    right = np.stack([r * np.sin(a), -r + r * np.cos(a)], axis=1)  # centre (0, -r), CW
    return Path(np.vstack([left, right]), closed=True)


@dataclass(frozen=True)
class PurePursuitConfig:
    """Follower settings (SI units).

    Attributes:
        lookahead: distance along the path from the robot's projection to its target (m).
        response_time: how long the robot takes to follow a change of command (s): the
            corner preview looks this much further ahead.
        lateral_gain, vy_max: sideways command per metre of cross-track error (1/s) and its
            limit (m/s); 0 gain: no sideways command.
        v_max: forward speed on a straight (m/s).
        omega_max: yaw-rate limit (rad/s).
        turn_in_place: beyond this bearing of the target (rad) the robot stops and turns.
        accel, yaw_accel: rate limits of the forward and yaw-rate commands (m/s^2, rad/s^2).
        goal_tolerance: the path is finished within this distance of its end (m).
        search_window: how far ahead of the last projection the next one may jump (m).
    """

    lookahead: float = 0.35
    v_max: float = 0.4
    omega_max: float = 0.6
    turn_in_place: float = 0.9
    accel: float = 0.5
    yaw_accel: float = 1.5
    goal_tolerance: float = 0.1
    search_window: float = 0.5
    lateral_gain: float = 1.0
    vy_max: float = 0.15
    response_time: float = 0.0

    def __post_init__(self) -> None:
        for name in ("lookahead", "v_max", "omega_max", "turn_in_place", "accel", "yaw_accel", "goal_tolerance",
                     "search_window", "vy_max"):
            check.positive(getattr(self, name), name)
        check.nonnegative(self.lateral_gain, "lateral_gain")
        check.nonnegative(self.response_time, "response_time")


class PurePursuit:
    """Velocity commands that walk a :class:`Path` (see the module docstring).

    Call :meth:`command` once per control tick with the robot's planar pose.
    """

    def __init__(self, path: Path, config: PurePursuitConfig | None = None) -> None:
        self.path = path
        self.config = config or PurePursuitConfig()
        self.s = 0.0  # arc length of the robot's projection, never decreasing
        self.finished = False
        self._cmd = np.zeros(3)

    def command(self, pose: np.ndarray, dt: float) -> np.ndarray:
        """``(v_x, v_y, omega_z)`` (3,) in the heading frame for ``pose = (x, y, yaw)``, after
        ``dt`` (s) since the last call."""
        cfg = self.config
        x, y, yaw = check.array(pose, (3,), "pose")
        dt = check.nonnegative(dt, "dt")
        path = self.path
        self.s, _ = path.project(np.array([x, y]), self.s, self.s + cfg.search_window)
        remaining = path.length - self.s
        goal = path.point(path.length)
        if remaining < cfg.goal_tolerance + 1e-9 and np.hypot(goal[0] - x, goal[1] - y) < cfg.goal_tolerance:
            self.finished = True
        target = path.point(self.s + cfg.lookahead)
        far = path.point(self.s + cfg.lookahead + cfg.v_max**2 / (2 * cfg.accel) + cfg.v_max * cfg.response_time)
        if self.finished:
            want = np.zeros(3)
        else:
            dx, dy = target[0] - x, target[1] - y
            c, s = math.cos(yaw), math.sin(yaw)
            fx, fy = c * dx + s * dy, -s * dx + c * dy  # target in the heading frame
            alpha = math.atan2(fy, fx)
            dist = max(math.hypot(fx, fy), 1e-6)
            gx, gy = far[0] - x, far[1] - y
            alpha_far = math.atan2(-s * gx + c * gy, c * gx + s * gy)
            if abs(alpha) > cfg.turn_in_place:
                v = 0.0
                w = math.copysign(cfg.omega_max, alpha)
            else:
                v = cfg.v_max * max(math.cos(alpha), 0.0) ** 2 * max(math.cos(alpha_far), 0.0) ** 2
                v = min(v, math.sqrt(2 * cfg.accel * max(remaining, 0.0)))  # stop at the end
                w = 2.0 * max(v, 0.1) * math.sin(alpha) / dist
                w = min(max(w, -cfg.omega_max), cfg.omega_max)
            near = path.point(self.s)
            e = -s * (x - near[0]) + c * (y - near[1])  # cross-track error along the heading's left
            vy = min(max(-cfg.lateral_gain * e, -cfg.vy_max), cfg.vy_max)
            want = np.array([v, vy, w])
        step = np.array([cfg.accel, cfg.accel, cfg.yaw_accel]) * dt
        self._cmd += np.clip(want - self._cmd, -step, step)
        return self._cmd.copy()
