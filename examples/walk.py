"""Walk at a commanded velocity with S2S foot placement (H-LIP or adaptive) on the TSC-QP.

    python examples/walk.py                                   # E1: 0 -> 0.5 -> 1.0 m/s forward, 0.3 m/s sideways
    python examples/walk.py --controller hlip --backend pybullet
    python examples/walk.py --preset lateral                  # T = 0.4 s, z0 = 0.65 m, lateral plateaus
    python examples/walk.py --payload 10 --profile 0:0:10,1.0:0:20    # E2: unknown 10 kg box
    python examples/walk.py --robot g1                        # the G1's own gait (walking.gaits)
    python examples/walk.py --robot go2                       # the Go2 trots (diagonal pairs: walking.trot)

Per 1 ms control tick (harness.episode): observe (measured state, foot contacts) -> plan
(gait clock, S2S step from the stepping controller, output references) -> QP (torques) ->
step the simulator. The controller always uses the nominal robot model: payloads, heavy
legs, pushes, slopes and velocity bias are unknown to it.
"""

from __future__ import annotations

import os
import sys

from harness.cli import (CONTROLLERS, add_plant_arguments, add_plot_argument, chosen_plot, finite_float, nonnegative_float,
                         parser, plant_draw, plant_options, positive_float, robot_description, setup_logging)
from walking.gaits import PRESETS, ROBOT_GAITS
from harness.recorder import TimeSeries, record_tick
from harness.results import (RunGuard, WallClock, close_all, exit_status, finish, finish_early, release_folder,
                             route_engine_warnings, run_dir)


def main(argv: list[str] | None = None) -> dict:
    # ---- the command line (checked before any heavy import: --help is fast)
    p = parser("walk", __doc__.splitlines()[0], robots=tuple(ROBOT_GAITS), default_duration=0.0, spec_files=True)
    p.add_argument("--controller", default="adaptive-state", choices=CONTROLLERS,
                   help="stepping controller (default %(default)s)")
    p.add_argument("--preset", default="sagittal", choices=sorted(PRESETS), help="gait and profile of E1")
    p.add_argument("--profile", default=None, help="velocity plateaus vx:vy:seconds or vx:vy:wz:seconds (m/s, rad/s, s), "
                   "comma-separated (default: the preset's)")
    p.add_argument("--T", dest="t_ssp", type=positive_float, default=None, help="step (single support) time, s")
    p.add_argument("--z0", type=positive_float, default=None, help="COM height, m")
    p.add_argument("--gamma", type=positive_float, default=0.2, help="adaptation gain (Gamma = gamma I)")
    p.add_argument("--dead-zone", type=nonnegative_float, nargs=2, default=(0.0, 0.0), metavar=("P", "V"),
                   help="state-tracking dead zone on the prediction error (m, m/s)")
    p.add_argument("--z-neg", type=finite_float, default=None,
                   help="end height of the swing foot Bezier, m (< 0: strike; default the gait's, -0.01 but for the G1)")
    p.add_argument("--gain", default="lqr", choices=("lqr", "deadbeat"), help="stepping feedback gain (default %(default)s)")
    p.add_argument("--impact-time", default="measured", choices=("measured", "nominal"),
                   help="horizon of the pre-impact prediction: measured step durations or T (default %(default)s)")
    p.add_argument("--safeguards", default="on", choices=("on", "off"),
                   help="learning safeguards of the adaptive controllers (README, 'Robustness'; default %(default)s)")
    p.add_argument("--accel", type=positive_float, default=0.5, help="rate limit of the velocity command, m/s^2")
    p.add_argument("--payload", type=nonnegative_float, default=0.0, help="unknown box on the pelvis, kg")
    p.add_argument("--leg-scale", type=positive_float, default=1.0, help="unknown leg mass/inertia factor")
    p.add_argument("--drag", default=None, help="horizontal drag on the pelvis 'Fx:Fy', ramped in over 5 s")
    p.add_argument("--push", default=None, help="pelvis pushes 'Fx:Fy:start:seconds,...' (N, s since the start)")
    p.add_argument("--slope", type=finite_float, default=0.0, help="floor slope about y, rad (> 0: the floor descends along +x, downhill walking forward)")
    p.add_argument("--velocity-bias", type=finite_float, default=0.0, help="bias on the forward COM velocity the stepping controller sees, m/s, ramped in over 5 s (E4)")
    p.add_argument("--estimator", default="true", choices=("true", "kf", "inekf"),
                   help="what the controller sees: the engine's state (true) or a filter on the sensors (default %(default)s)")
    add_plant_arguments(p)
    add_plot_argument(p)
    args = p.parse_args(argv)
    if args.robot.lower().endswith(".toml"):
        robot_description(args.robot, p)  # a spec whose files do not read: one line, before anything else
    try:
        from harness.commands import parse_drag, parse_profile, parse_pushes
        from walking.gaits import gait

        g = gait(args.robot, args.preset)
        t_ssp = g.t_ssp if args.t_ssp is None else args.t_ssp
        z0 = g.z0 if args.z0 is None else args.z0
        plateaus = parse_profile(g.profile if args.profile is None else args.profile)
        drag = parse_drag(args.drag) if args.drag is not None else None
        pushes = parse_pushes(args.push) if args.push is not None else []
        if t_ssp > 2.0 or z0 > 2.0:
            raise ValueError(f"--T and --z0 must be at most 2 (s, m), got {t_ssp:g} and {z0:g}")
        if abs(args.slope) >= 0.5:
            raise ValueError(f"--slope must be within (-0.5, 0.5) rad, got {args.slope}")
        if abs(args.velocity_bias) > 5.0:
            raise ValueError(f"--velocity-bias must be within [-5, 5] m/s, got {args.velocity_bias}")
        if args.payload > 1000.0:
            raise ValueError(f"--payload must be <= 1000 kg, got {args.payload}")
        if args.leg_scale > 100.0:
            raise ValueError(f"--leg-scale must be <= 100, got {args.leg_scale}")
        import planners
        from walking.gaits import walking_config

        cfg = walking_config(args.robot, args.preset, t_ssp=t_ssp, z0=z0, controller=args.controller,
                             gamma=args.gamma, dead_zone=tuple(args.dead_zone),
                             **({} if args.z_neg is None else {"z_neg": args.z_neg}),
                             impact_time=args.impact_time, gain=args.gain,
                             safeguards=planners.Safeguards() if args.safeguards == "on" else planners.Safeguards.off(),
                             # on a slope the swing foot lands parallel to the stance foot (as in the paper)
                             swing_orientation="stance" if args.slope else "level")
    except ValueError as err:
        p.error(str(err))
    draw = plant_draw(args, p)
    user_plant = plant_options(args, p)
    if user_plant and (args.payload or args.leg_scale != 1.0):
        p.error("--payload and --leg-scale change stepwise's generated plant; with --plant edit your file instead")
    setup_logging()
    out = run_dir(args)
    try:
        head = {"robot": args.robot, "backend": args.backend, "controller": args.controller,
                "estimator": args.estimator, "argv": argv or sys.argv[1:]}
        return walk(args, out, head, cfg, plateaus, drag, pushes, draw, user_plant, g.fall_height)
    finally:
        release_folder(out)  # (done by finish; again here in case a bug escaped before it)


def walk(args, out: str, head: dict, cfg, plateaus, drag, pushes, draw, user_plant: dict, fall_height: float) -> dict:
    """Load the models, walk, write the results (whatever stops the walk)."""
    import numpy as np

    import backends
    import robots
    from harness import seeds
    from harness.commands import Disturbances, VelocityBiasRamp, VelocityProfile, pelvis_force
    from harness import estimation_loop
    from harness.episode import Episode
    from harness.falls import walking_falls
    from harness.metrics import foothold_drift, heading_summary, mean_step_duration, plateau_velocities
    from harness.plots import walk_plot, walk_title
    from harness.files import write_json
    from harness.quality import frame_rotations, qp_report, quality_from_series
    from walking import make_walking_controller

    route_engine_warnings()  # (MuJoCo's warnings to the log: no MUJOCO_LOG.TXT in the working folder)

    t_walk = cfg.settle_time + cfg.launch_time  # the command starts after settling and the launch
    profile = VelocityProfile(plateaus, t_walk, args.accel)
    run_seed = seeds.draw(args.seed)  # None for --seed 0, the nominal run
    series = TimeSeries()
    sim = viewer = episode = walker = None
    plant_reset_residual = None  # a user plant's own loop residual after the reset, m
    clock = WallClock()
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        # ---- the plant (what the engine simulates) and the controller's model (nominal: the
        # payload, heavy legs, randomized or user plant are unknown to it)
        plant = robots.load(args.robot, payload_mass=args.payload, leg_mass_scale=args.leg_scale, plant=draw)
        nominal = robots.load(args.robot)
        sim = backends.make(args.backend, plant, slope=args.slope, **user_plant)
        walker = make_walking_controller(nominal, cfg)  # a trot for a trotting gait (walking.gaits)
        # springs loaded as at rest; --seed N > 0: a launch velocity and sensor noise drawn from N
        seeds.reset(sim, walker.equilibrium_configuration(plant.q_stand), run_seed)
        plant_reset_residual = getattr(sim, "reset_loop_residual", None)
        sim = estimation_loop.wrap(sim, nominal, args.estimator, args.seed)  # (true: sim itself)
        if args.viz:
            import viz

            viewer = viz.open_viewer(nominal, args.viz)
            if viewer is not None:
                viewer.set_floor(args.slope)
        disturbances = Disturbances(pelvis_force=pelvis_force(drag, pushes, t_walk),
                                    velocity_bias=VelocityBiasRamp(args.velocity_bias, t_walk) if args.velocity_bias
                                    else None)
        duration = args.duration or float(profile.ends[-1])
        solves_before = walker.wbc.qp.solves  # (the QP diagnostics' tick times count from here)
        # ---- the closed loop: observe -> plan step -> QP -> torques -> step the engine, every 1 ms
        record = (None if args.estimator == "true"
                  else estimation_loop.estimation_record(record_tick, sim))
        episode = Episode(nominal, sim, walker, profile, disturbances, series, fall=walking_falls(fall_height),
                          viewer=viewer, record=record)
        ticks = int(round(duration / sim.control_dt))
        episode.run(duration, guard, progress=f"walk {args.controller}/{args.backend}",
                    note=f"running {args.controller} on {args.robot}/{args.backend}: {ticks} ticks ({duration:g} s) "
                         f"-> {out}")
    close_all(sim, viewer)
    if episode is None or not guard.started:
        return finish_early(out, head, guard, clock.elapsed())
    # ---- what the walk measured
    sim_time, wall = episode.sim_time, episode.wall_s
    steps = episode.steps
    plateaus_measured = plateau_velocities(steps, profile)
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
        "t_ssp": cfg.t_ssp, "z0": cfg.z0, "impact_time": args.impact_time, "gain": args.gain,
        "mean_step_duration_s": mean_step_duration(steps), "gamma": args.gamma, "payload_kg": args.payload,
        "leg_scale": args.leg_scale, "slope_rad": args.slope, "drag": args.drag, "push": args.push,
        "velocity_bias": args.velocity_bias,
        # E5's drift (with --drag): foothold displacement from touchdown 80 to 100 over its time, m/s
        # (None: fewer than 101 touchdowns)
        **({"drift_m_per_s": foothold_drift(np.array([s.t for s in steps]),
                                            np.array([s.foothold for s in steps]).reshape(-1, 3))}
           if drag is not None else {}),
        "plant": None if draw is None else draw.to_dict(), "plant_file": args.plant, "plant_map": args.plant_map,
        "plant_mass_kg": plant.total_mass if not user_plant else None,
        "seed": args.seed, "seed_perturbation": None if run_seed is None else run_seed.to_dict(),
        "plant_reset_loop_residual_m": plant_reset_residual,
        "safeguards": args.safeguards, "learning": report["learning"],
        "steps": report["steps"], "estimator_updates": report["estimator_updates"],
        "estimator_refusals": report["estimator_refusals"],
        "plateaus": plateaus_measured,
        "estimation": estimation_loop.estimation_summary(series.arrays()),
        "estimator_update_time": estimation_loop.update_timing(sim),
        **heading_summary(steps, episode.last.telemetry.base_heading_cmd if episode.last else 0.0),
        # how well the whole-body layer held the gait (t >= 3 s, the plant's own COM and pelvis)
        "quality": quality_from_series(series.arrays(), z0=cfg.z0, t_ssp=cfg.t_ssp, qp_failures=report["qp_failures"],
                                       torque_limit=nominal.torque_limit,
                                       joint_names=list(nominal.actuated_joints),
                                       torso_rotation=(frame_rotations(nominal, series.arrays()["q"], cfg.torso_frame)
                                                       if cfg.torso_frame and series.rows("t") else None)),
    }
    title = walk_title(args.robot, args.controller, args.backend, payload=args.payload, drag=args.drag,
                       push=args.push, slope=args.slope, velocity_bias=args.velocity_bias, leg_scale=args.leg_scale,
                       plant_label=None if draw is None else draw.label, plant_file=args.plant)
    meta = {"title": title, "plateaus": plateaus_measured, "fell_at": sim_time if episode.fell else None,
            "z0": cfg.z0, "quality": summary["quality"]}
    summary = finish(out, summary, series, chosen_plot(args, lambda s, png: walk_plot(s, png, meta)))
    for pl in plateaus_measured:
        yaw = f" yaw rate {pl['yaw_rate']:.3f} rad/s" if pl.get("yaw_rate") is not None and pl["commanded_yaw_rate"] else ""
        fmt = (lambda xs: "--" if xs is None else "[" + ", ".join(f"{x:+.3f}" for x in xs) + "]")
        print(f"  plateau {pl['commanded']}: measured {fmt(pl['measured'])} error {fmt(pl['error'])}{yaw}")
    return summary


if __name__ == "__main__":
    sys.exit(exit_status(main()))
