"""Follow a path on the floor: pure pursuit turns the robot's pose into (v_x, v_y, omega_z).

    python examples/path.py --path square                   # a 2 m x 2 m square
    python examples/path.py --path figure8 --backend pybullet
    python examples/path.py --path waypoints.csv           # x,y per line (m), from the start pose

Per 1 ms control tick: observe -> the follower's command from the measured base pose
(planners.PurePursuit) -> plan (gait clock, S2S step, turning heading) -> QP -> torques ->
step the simulator. The path is laid out from the robot's start pose (its first point at
the base, its first segment along the base heading). summary.json reports the cross-track
error of the COM track (RMS and max, m), the time to finish and ``finished``.
"""

from __future__ import annotations

import logging
import os
import sys
from collections import deque

import numpy as np

from harness.cli import CONTROLLERS, parser, plant_draw, plant_options, positive_float, refuse
from harness.results import exit_status, release_folder, run_dir

PATHS = ("square", "figure8")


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
    planners.Path(pts)  # raises on < 2 points, non-finite or repeated waypoints
    return pts


class PathCommand:
    """The command source of :func:`walk.run`: pure pursuit of a path laid out from the start pose.

    Before ``t0`` (settle and launch) it commands zero; from then on the follower's
    ``(v_x, 0, omega_z)``; ``done`` once the path is finished and the robot has stood for
    ``settle_after`` s. The follower sees the base pose averaged over ``smoothing`` s (one
    walking period, two steps): the pelvis sways +-5 cm sideways and +-3 deg in yaw within
    each period, and pursuit of the raw pose turns that sway into a yaw-rate command that
    swings +-0.3 rad/s on a straight.
    """

    def __init__(self, waypoints: np.ndarray, closed: bool, config, t0: float, time_limit: float,
                 settle_after: float = 1.0, smoothing: float = 0.52) -> None:
        self.waypoints, self.closed, self.config = waypoints, closed, config
        self.t0, self.ends = t0, np.array([t0 + time_limit])
        self.settle_after = settle_after
        self.follower = None
        self.path = None
        self.t_finished: float | None = None
        self.done = False
        self.viewer = None  # set by examples/path.py's --viz: the path is drawn once laid out
        from robots.spatial import base_yaw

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
        if self.viewer is not None:
            self.viewer.set_path(self.path.points[:, :2])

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


def path_summary(walker, command: PathCommand, series: dict) -> dict:
    """Cross-track error of the COM track from the start of the follower to its finish."""
    import walk

    out = {"path_length_m": command.path.length if command.path is not None else None,
           "finished": command.t_finished is not None,
           "time_to_finish_s": None if command.t_finished is None else command.t_finished - command.t0,
           "cross_track_rms_m": None, "cross_track_max_m": None, **walk.heading_summary(walker)}
    if command.path is None or "t" not in series:
        return out
    t, com = series["t"], series["com"]
    end = command.t_finished if command.t_finished is not None else t[-1]
    sel = (t >= command.t0) & (t <= end)
    if sel.any():
        err = command.path.cross_track(com[sel, :2])
        out["cross_track_rms_m"] = float(np.sqrt(np.mean(err**2)))
        out["cross_track_max_m"] = float(err.max())
    out["waypoints"] = command.path.points.tolist()
    return out


def plot(series: dict[str, np.ndarray], path: str, command: PathCommand | None = None) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1, 1.3]})
    if command is not None and command.path is not None:
        pts = command.path.points
        ax[0].plot(pts[:, 0], pts[:, 1], "k--", lw=1.5, label="path")
        ax[0].plot(pts[0, 0], pts[0, 1], "ko", label="start")
    if "com" in series:
        ax[0].plot(series["com"][:, 0], series["com"][:, 1], "-", lw=1.2, label="COM track")
    if "step_foothold" in series:
        fh = series["step_foothold"]
        ax[0].plot(fh[:, 0], fh[:, 1], ".", ms=4, alpha=0.6, label="footholds")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].set_xlabel("x (m)")
    ax[0].set_ylabel("y (m)")
    ax[0].set_title("from above")
    if "t" in series:
        t, cmd = series["t"], series["v_cmd"]
        ax[1].plot(t, cmd[:, 0], label="commanded vx (m/s)")
        ax[1].plot(t, cmd[:, 2], label="commanded wz (rad/s)")
        if command is not None and command.path is not None:
            ax[1].plot(t, command.path.cross_track(series["com"][:, :2]), label="cross-track error (m)")
    ax[1].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    p = parser("path", __doc__.splitlines()[0], default_duration=0.0)
    p.add_argument("--controller", default="adaptive-state", choices=CONTROLLERS,
                   help="stepping controller (default %(default)s)")
    p.add_argument("--path", default="square", help="square (2 m), figure8 (1 m lobes) or a CSV file of x,y waypoints")
    p.add_argument("--closed", action="store_true", help="a CSV path returns to its first waypoint")
    p.add_argument("--speed", type=positive_float, default=0.4, help="forward speed on straights, m/s")
    p.add_argument("--yaw-rate", type=positive_float, default=0.6, help="yaw-rate limit, rad/s")
    p.add_argument("--lookahead", type=positive_float, default=0.35, help="pure-pursuit lookahead, m")
    from harness.cli import add_plant_arguments

    add_plant_arguments(p)
    args = p.parse_args(argv)
    if args.speed > 1.5 or args.yaw_rate > 2.0:
        refuse(f"--speed must be <= 1.5 m/s and --yaw-rate <= 2 rad/s, got {args.speed:g} and {args.yaw_rate:g}")
    try:
        waypoints = load_waypoints(args.path)
        import planners
        from wbc.walking import WalkingConfig

        closed = args.path in PATHS or args.closed
        follower = planners.PurePursuitConfig(lookahead=args.lookahead, v_max=args.speed, omega_max=args.yaw_rate)
        cfg = WalkingConfig(controller=args.controller)
    except ValueError as err:
        refuse(str(err))
    draw = plant_draw(args, p)
    user_plant = plant_options(args, p)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    length = planners.Path(waypoints, closed=closed).length
    t0 = cfg.settle_time + cfg.launch_time
    time_limit = args.duration - t0 if args.duration else 2.5 * length / args.speed + 10.0
    if time_limit <= 0:
        refuse(f"--duration must exceed the {t0:g} s of settling and launch, got {args.duration:g}")
    command = PathCommand(waypoints, closed, follower, t0, time_limit)
    args.payload, args.leg_scale, args.slope, args.velocity_bias = 0.0, 1.0, 0.0, 0.0  # what walk.run reads
    args.impact_time, args.gain, args.gamma, args.drag, args.push = cfg.impact_time, cfg.gain, cfg.gamma, None, None
    args.safeguards = "on"
    out = run_dir(args)
    head = {"robot": args.robot, "backend": args.backend, "controller": args.controller, "path": args.path,
            "argv": argv or sys.argv[1:]}
    import walk

    try:
        return walk.run(args, out, head, cfg, command, None, [], draw, user_plant,
                        plot_fn=lambda series, png: plot(series, png, command), measure=path_summary,
                        on_viewer=lambda viewer: setattr(command, "viewer", viewer))
    finally:
        release_folder(out)


if __name__ == "__main__":
    sys.exit(exit_status(main()))
