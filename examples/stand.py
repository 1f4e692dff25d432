"""Stand and balance with the whole-body QP: hold, push, or lower and raise the COM.

    python examples/stand.py --robot cassie --backend mujoco --duration 20
    python examples/stand.py --push 40 --push-direction y          # 40 N sideways for 0.5 s
    python examples/stand.py --dip 0.15 --duration 6               # COM down 15 cm and back in 4 s
    python examples/stand.py --robot go2 --backend pybullet         # also g1, bolt, or my_robot.toml
    python examples/stand.py --torque-limit-scale 0.01 --duration 2 # QP limits 1 %: infeasible, relaxed (wbc.qp)

The loop (harness.episode), once per 1 ms control tick: observe the state -> set the task
references (the COM height command) -> solve the QP -> send the torques -> step the simulator.
"""

from __future__ import annotations

import os
import sys

from harness.cli import (MAX_DURATION, add_plant_arguments, add_plot_argument, bounded_float, chosen_plot, finite_float,
                         nonnegative_float, parser, plant_draw, plant_options, robot_description, setup_logging)

import numpy as np  # noqa: E402  (after harness.cli: a Ctrl-C while numpy imports is one line)

from harness.commands import PUSH_DIRECTIONS as DIRECTIONS  # noqa: E402
from harness.recorder import TimeSeries  # noqa: E402
from harness.results import (RunGuard, WallClock, close_all, exit_status, finish, finish_early,  # noqa: E402
                             release_folder, route_engine_warnings, run_dir)


def plot(series: dict[str, np.ndarray], path: str) -> None:
    import matplotlib.pyplot as plt

    t = series["t"]
    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax[0].plot(t, series["height_error"] * 100, label="pelvis height error")
    ax[0].plot(t, (series["com"][:, 2] - series["com_ref"][:, 2]) * 100, label="COM height tracking error")
    ax[0].set_ylabel("cm")
    ax[0].legend()
    ax[1].plot(t, series["tilt_deg"])
    ax[1].set_ylabel("base tilt (deg)")
    ax[2].plot(t, series["com"][:, 2], label="COM z")
    ax[2].plot(t, series["com_ref"][:, 2], "--", label="COM z reference")
    ax[2].plot(t, series["com"][:, 0], label="COM x")
    ax[2].plot(t, series["com"][:, 1], label="COM y")
    ax[2].set_ylabel("m")
    ax[2].legend()
    ax[3].plot(t, series["push"][:, :2])
    ax[3].set_ylabel("push (N)")
    ax[3].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def check_robot(name: str, p) -> None:
    """Refuse (one line, exit 2) a bad spec file, or a robot that cannot stand still.

    Standing still needs a support polygon with an area: at least three contact points. A
    point-foot biped (Bolt: two points) balances only by stepping (examples/walk.py).
    """
    desc = robot_description(name, p)
    if len(desc.contacts) < 3:
        p.error(f"--robot {name}: its {len(desc.contacts)} contact point(s) span no support area, so it cannot stand "
                f"still; step in place with examples/walk.py --robot {name}")


def main(argv: list[str] | None = None) -> dict:
    # ---- the command line (checked before any heavy import: --help is fast)
    p = parser("stand", __doc__.splitlines()[0], robots=("cassie", "g1", "bolt", "go2"), default_duration=10.0,
               spec_files=True)
    p.add_argument("--push", type=nonnegative_float, default=0.0, help="horizontal push on the pelvis, N")
    p.add_argument("--push-direction", default="x", choices=sorted(DIRECTIONS))
    p.add_argument("--push-at", type=bounded_float(0.0, MAX_DURATION, " s"), default=2.0, help="push start, s")
    p.add_argument("--push-for", type=bounded_float(0.0, MAX_DURATION, " s", low_open=True), default=0.5,
                   help="push duration, s")
    p.add_argument("--dip", type=finite_float, default=0.0, help="lower the COM by this much and raise it back, m")
    p.add_argument("--dip-at", type=bounded_float(0.0, MAX_DURATION, " s"), default=1.0, help="start of the COM dip, s")
    p.add_argument("--torque-limit-scale", type=bounded_float(0.0, 1.0, low_open=True), default=1.0,
                   help="the QP's torque limits as this fraction of the robot's, in (0, 1] (the plant's stay): "
                        "below what standing needs, the QP is infeasible and solved relaxed (see wbc.qp)")
    add_plant_arguments(p)
    add_plot_argument(p)
    args = p.parse_args(argv)
    check_robot(args.robot, p)
    draw = plant_draw(args, p)
    user_plant = plant_options(args, p)
    if args.push > 5000.0:
        p.error(f"--push must be <= 5000 N, got {args.push:g}")
    if not 0 <= args.dip < 0.4:
        p.error(f"--dip must be in [0, 0.4) m, got {args.dip:g}")
    setup_logging()
    out = run_dir(args)
    np.random.seed(args.seed)
    head = {"robot": args.robot, "backend": args.backend, "argv": argv or sys.argv[1:]}
    try:
        return stand(args, out, head, draw, user_plant)
    finally:
        release_folder(out)  # (done by finish; again here in case a bug escaped before it)


def stand(args, out: str, head: dict, draw, user_plant: dict) -> dict:
    """Load the models, stand, write the results (whatever stops the run)."""
    import backends
    import robots
    from harness.commands import ComDip, Disturbances
    from harness.episode import Episode
    from harness.falls import standing_falls
    from harness.files import write_json
    from harness.quality import qp_report
    from robots.spatial import base_tilt_deg
    from walking import StandingController

    route_engine_warnings()  # (MuJoCo's warnings to the log: no MUJOCO_LOG.TXT in the working folder)

    series = TimeSeries()
    timing: dict[str, list[float]] = {"pinocchio": [], "assemble": [], "solve": [], "sim": []}
    sim = viewer = episode = ctrl = None
    clock = WallClock()
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        # ---- the controller's model and the plant the engine simulates
        robot = robots.load(args.robot)
        sim = backends.make(args.backend, robots.load(args.robot, plant=draw) if draw else robot, **user_plant)
        ctrl = StandingController(robot)
        q0 = ctrl.equilibrium_configuration(robot.q_stand)  # springs loaded as at rest
        sim.reset(q0)
        ctrl.start(q0)
        if args.torque_limit_scale != 1.0:  # (after the equilibrium, which needs the robot's own limits)
            ctrl.wbc.qp.set_torque_limit(robot.torque_limit * args.torque_limit_scale)
        solves_before = ctrl.wbc.qp.solves  # (the QP diagnostics' tick times count from here)
        push = backends.pulse(args.push * np.array([*DIRECTIONS[args.push_direction], 0.0]), args.push_at,
                              args.push_for)
        if args.viz:
            import viz

            viewer = viz.open_viewer(robot, args.viz)
        z0 = q0[2]

        def record(series: TimeSeries, tick) -> None:
            """What a standing tick records (the measured state the controller saw)."""
            tel, q = tick.telemetry, tick.measured.q
            dz = tick.command[0]  # the COM height offset commanded
            series.add(t=tick.t, q=q, com=tel.com, com_ref=tel.com_ref, height_error=q[2] - (z0 + dz),
                       tilt_deg=base_tilt_deg(q), tau=tel.tau, solved=tel.solved, push=push(tick.t))
            timing["sim"].append(tick.step_s)
            for k in ("pinocchio", "assemble", "solve"):
                timing[k].append(tel.timings[k])

        # ---- the closed loop: observe -> COM reference -> QP -> torques -> step the engine, every 1 ms
        episode = Episode(robot, sim, ctrl, ComDip(args.dip_at, args.dip), Disturbances(pelvis_force=push), series,
                          record=record, fall=standing_falls(z0), viewer=viewer)
        ticks = int(round(args.duration / sim.control_dt))
        episode.run(args.duration, guard, progress=f"stand {args.robot}/{args.backend}",
                    note=f"running {args.robot}/{args.backend}: {ticks} ticks ({args.duration:g} s) -> {out}")
    close_all(sim, viewer)
    if episode is None or not guard.started:
        return finish_early(out, head, guard, clock.elapsed())
    # ---- what the run measured
    arr = series.arrays()
    sim_time, wall = episode.sim_time, episode.wall_s
    ticks = len(arr.get("t", ()))

    def stats(x):
        x = np.asarray(x) * 1e6
        return {"median_us": float(np.median(x)), "p99_us": float(np.percentile(x, 99))} if len(x) else None

    def worst(x):
        return float(np.max(x)) if ticks else None

    qp_brief, qp_record = qp_report(ctrl.wbc.qp_diagnostics(), solves_before, sim.control_dt)
    if qp_record["events"]:  # a relaxed or failed solve happened: the rows it named
        write_json(os.path.join(out, "qp_diagnostics.json"), qp_record)
    summary = {
        **head, "fell": episode.fell, **guard.fields(), "sim_time_s": sim_time, "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else 0.0, "ticks": ticks, "qp_failures": int(ctrl.qp_failures),
        "qp_relaxed": int(ctrl.wbc.qp_relaxed), "qp_diagnostics": qp_brief, "torque_limit_scale": args.torque_limit_scale,
        "qp_solved_fraction": float(np.mean(arr["solved"])) if ticks else None,
        "max_height_error_m": worst(np.abs(arr["height_error"])) if ticks else None,
        "max_tilt_deg": worst(arr["tilt_deg"]) if ticks else None,
        "max_com_tracking_error_m": worst(np.linalg.norm(arr["com"] - arr["com_ref"], axis=1)) if ticks else None,
        "push_N": args.push, "push_direction": args.push_direction, "dip_m": args.dip,
        "tick_timings": {k: stats(v[:ticks]) for k, v in timing.items()},
    }
    return finish(out, summary, series, chosen_plot(args, plot))


if __name__ == "__main__":
    sys.exit(exit_status(main()))
