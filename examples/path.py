"""Follow a path on the floor: pure pursuit turns the robot's pose into (v_x, v_y, omega_z).

    python examples/path.py --path square                   # a 2 m x 2 m square
    python examples/path.py --path figure8 --backend pybullet
    python examples/path.py --path waypoints.csv           # x,y per line (m), from the start pose

Per 1 ms control tick (harness.episode): observe -> the follower's command from the measured
base pose (harness.commands.PathCommand, planners.PurePursuit) -> plan (gait clock, S2S step,
turning heading) -> QP -> torques -> step the simulator. The path is laid out from the
robot's start pose (its first point at the base, its first segment along the base heading).
summary.json reports the cross-track error of the COM track (RMS and max, m), the time to
finish and ``finished``. With ``--estimator kf|inekf`` the follower and the controller see the
filter's estimate (harness.estimation_loop): ``cross_track_*`` is then that of the estimated COM
track (what the robot believes), ``cross_track_true_*`` that of the plant's own COM (the engine),
and ``estimation`` the estimator's errors.
"""

from __future__ import annotations

import os
import sys

from harness.cli import (CONTROLLERS, add_plant_arguments, add_plot_argument, chosen_plot, parser, plant_draw,
                         plant_options, positive_float, refuse, setup_logging)

import numpy as np  # noqa: E402  (after harness.cli: a Ctrl-C while numpy imports is one line)

from harness.recorder import TimeSeries, record_tick  # noqa: E402
from harness.results import (RunGuard, WallClock, close_all, exit_status, finish, finish_early, release_folder,
                             route_engine_warnings, run_dir)

PATHS = ("square", "figure8")


def path_summary(command, series: dict) -> dict:
    """Cross-track error of the COM track from the start of the follower to its finish."""
    out = {"path_length_m": command.path.length if command.path is not None else None,
           "finished": command.t_finished is not None,
           "time_to_finish_s": None if command.t_finished is None else command.t_finished - command.t0,
           "cross_track_rms_m": None, "cross_track_max_m": None}
    if command.path is None or "t" not in series:
        return out
    t, com = series["t"], series["com"]
    end = command.t_finished if command.t_finished is not None else t[-1]
    sel = (t >= command.t0) & (t <= end)
    if sel.any():
        err = command.path.cross_track(com[sel, :2])
        out["cross_track_rms_m"] = float(np.sqrt(np.mean(err**2)))
        out["cross_track_max_m"] = float(err.max())
    return out


def true_track_summary(command, series: dict) -> dict:
    """``cross_track_true_rms_m`` / ``_max_m``: :func:`path_summary`'s figures of the plant's own COM
    (``plant_com``, from the engine) instead of the controller's (at the estimated state)."""
    if "plant_com" not in series:
        return {"cross_track_true_rms_m": None, "cross_track_true_max_m": None}
    s = path_summary(command, {**series, "com": series["plant_com"]})
    return {"cross_track_true_rms_m": s["cross_track_rms_m"], "cross_track_true_max_m": s["cross_track_max_m"]}


def plot(series: dict[str, np.ndarray], path: str, command=None) -> None:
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
    # ---- the command line (checked before any heavy import: --help is fast)
    p = parser("path", __doc__.splitlines()[0], default_duration=0.0)
    p.add_argument("--controller", default="adaptive-state", choices=CONTROLLERS,
                   help="stepping controller (default %(default)s)")
    p.add_argument("--path", default="square", help="square (2 m), figure8 (1 m lobes) or a CSV file of x,y waypoints")
    p.add_argument("--closed", action="store_true", help="a CSV path returns to its first waypoint")
    p.add_argument("--speed", type=positive_float, default=0.4, help="forward speed on straights, m/s")
    p.add_argument("--yaw-rate", type=positive_float, default=0.6, help="yaw-rate limit, rad/s")
    p.add_argument("--lookahead", type=positive_float, default=0.35, help="pure-pursuit lookahead, m")
    p.add_argument("--estimator", default="true", choices=("true", "kf", "inekf"),
                   help="what the controller sees: the engine's state (true) or a filter on the sensors (default %(default)s)")
    add_plant_arguments(p)
    add_plot_argument(p)
    args = p.parse_args(argv)
    if args.speed > 1.5 or args.yaw_rate > 2.0:
        refuse(f"--speed must be <= 1.5 m/s and --yaw-rate <= 2 rad/s, got {args.speed:g} and {args.yaw_rate:g}")
    try:
        import planners
        from harness.commands import PathCommand, load_waypoints
        from walking.gaits import gait, walking_config

        try:
            waypoints = load_waypoints(args.path)
            closed = args.path in PATHS or args.closed
            planners.Path(waypoints, closed=closed)  # (coinciding waypoints and the like: refused now)
        except (ValueError, OSError, UnicodeDecodeError) as err:
            why = err.strerror if isinstance(err, OSError) and err.strerror else str(err).strip().splitlines()[0]
            raise ValueError(why if why.startswith("--path") else f"--path {args.path!r}: {why}") from None
        follower = planners.PurePursuitConfig(lookahead=args.lookahead, v_max=args.speed, omega_max=args.yaw_rate)
        cfg = walking_config(args.robot, controller=args.controller)
    except ValueError as err:
        refuse(str(err))
    draw = plant_draw(args, p)
    user_plant = plant_options(args, p)
    setup_logging()
    length = planners.Path(waypoints, closed=closed).length
    t0 = cfg.settle_time + cfg.launch_time
    time_limit = args.duration - t0 if args.duration else 2.5 * length / args.speed + 10.0
    if time_limit <= 0:
        refuse(f"--duration must exceed the {t0:g} s of settling and launch, got {args.duration:g}")
    command = PathCommand(waypoints, closed, follower, t0, time_limit)
    out = run_dir(args)
    head = {"robot": args.robot, "backend": args.backend, "controller": args.controller, "path": args.path,
            "estimator": args.estimator, "argv": argv or sys.argv[1:]}
    try:
        return follow(args, out, head, cfg, command, draw, user_plant, gait(args.robot).fall_height)
    finally:
        release_folder(out)


def follow(args, out: str, head: dict, cfg, command, draw, user_plant: dict, fall_height: float) -> dict:
    """Load the models, follow the path, write the results (whatever stops the walk)."""
    import backends
    import robots
    from harness import estimation_loop, seeds
    from harness.episode import Episode
    from harness.falls import walking_falls
    from harness.metrics import heading_summary, mean_step_duration
    from harness.files import write_json
    from harness.quality import frame_rotations, qp_report, quality_from_series
    from walking import WalkingController

    route_engine_warnings()  # (MuJoCo's warnings to the log: no MUJOCO_LOG.TXT in the working folder)

    run_seed = seeds.draw(args.seed)  # None for --seed 0, the nominal run
    series = TimeSeries()
    sim = viewer = episode = walker = None
    clock = WallClock()
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        plant = robots.load(args.robot, plant=draw)
        nominal = robots.load(args.robot)  # the controller's model
        sim = backends.make(args.backend, plant, **user_plant)
        walker = WalkingController(nominal, cfg)
        # springs loaded as at rest; --seed N > 0: a launch velocity and sensor noise drawn from N
        seeds.reset(sim, walker.equilibrium_configuration(plant.q_stand), run_seed)
        sim = estimation_loop.wrap(sim, nominal, args.estimator, args.seed)  # (true: sim itself)
        if args.viz:
            import viz

            viewer = viz.open_viewer(nominal, args.viz)
            if viewer is not None:
                viewer.set_floor(0.0)
                command.on_layout = lambda path: viewer.set_path(path.points[:, :2])  # drawn once laid out
        duration = args.duration or float(command.ends[-1])
        solves_before = walker.wbc.qp.solves  # (the QP diagnostics' tick times count from here)
        # ---- the closed loop: observe -> follower's command -> plan step -> QP -> torques -> step, every 1 ms
        record = (None if args.estimator == "true"
                  else estimation_loop.estimation_record(record_tick, sim))
        episode = Episode(nominal, sim, walker, command, None, series, fall=walking_falls(fall_height), viewer=viewer,
                          record=record)
        ticks = int(round(duration / sim.control_dt))
        episode.run(duration, guard, progress=f"path {args.controller}/{args.backend}",
                    note=f"running {args.controller} on {args.robot}/{args.backend}: {ticks} ticks ({duration:g} s) "
                         f"-> {out}")
    close_all(sim, viewer)
    if episode is None or not guard.started:
        return finish_early(out, head, guard, clock.elapsed())
    # ---- what the walk measured
    sim_time, wall = episode.sim_time, episode.wall_s
    steps = episode.steps
    report = walker.diagnostics()
    qp_relaxed = int(walker.wbc.qp_relaxed)
    qp_brief, qp_record = qp_report(walker.wbc.qp_diagnostics(), solves_before, sim.control_dt)
    if qp_record["events"]:  # a relaxed or failed solve happened: the rows it named
        write_json(os.path.join(out, "qp_diagnostics.json"), qp_record)
    summary = {
        **head, "fell": episode.fell, **guard.fields(),
        "sim_time_s": sim_time, "wall_time_s": wall, "realtime_factor": sim_time / wall if wall > 0 else 0.0,
        "ticks": series.rows("t"), "qp_failures": report["qp_failures"], "qp_relaxed": qp_relaxed,
        "qp_diagnostics": qp_brief,
        "t_ssp": cfg.t_ssp, "z0": cfg.z0, "impact_time": cfg.impact_time, "gain": cfg.gain,
        "mean_step_duration_s": mean_step_duration(steps), "gamma": cfg.gamma, "payload_kg": 0.0, "leg_scale": 1.0,
        "slope_rad": 0.0, "drag": None, "push": None, "velocity_bias": 0.0,
        "plant": None if draw is None else draw.to_dict(), "plant_file": args.plant, "plant_map": args.plant_map,
        "plant_mass_kg": plant.total_mass if not user_plant else None,
        "seed": args.seed, "seed_perturbation": None if run_seed is None else run_seed.to_dict(),
        "safeguards": "on", "learning": report["learning"],
        "steps": report["steps"], "estimator_updates": report["estimator_updates"],
        "estimator_refusals": report["estimator_refusals"],
        **path_summary(command, series.arrays()),
        **({} if args.estimator == "true" else true_track_summary(command, series.arrays())),
        **({} if args.estimator == "true" else {"estimation": estimation_loop.estimation_summary(series.arrays()),
                                                "estimator_update_time": estimation_loop.update_timing(sim)}),
        **heading_summary(steps, episode.last.telemetry.base_heading_cmd if episode.last else 0.0),
        "quality": quality_from_series(series.arrays(), z0=cfg.z0, t_ssp=cfg.t_ssp, qp_failures=report["qp_failures"],
                                       torque_limit=nominal.torque_limit,
                                       joint_names=list(nominal.actuated_joints),
                                       torso_rotation=(frame_rotations(nominal, series.arrays()["q"], cfg.torso_frame)
                                                       if cfg.torso_frame and series.rows("t") else None)),
    }
    if command.path is not None and series.rows("t"):
        summary["waypoints"] = command.path.points.tolist()
    return finish(out, summary, series, chosen_plot(args, lambda s, png: plot(s, png, command)))


if __name__ == "__main__":
    sys.exit(exit_status(main()))
