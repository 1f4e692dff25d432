"""Stand and balance with the whole-body QP: hold, push, or lower and raise the COM.

    python examples/stand.py --robot cassie --backend mujoco --duration 20
    python examples/stand.py --push 40 --push-direction y          # 40 N sideways for 0.5 s
    python examples/stand.py --dip 0.15 --duration 6               # COM down 15 cm and back in 4 s
    python examples/stand.py --robot go2 --backend pybullet         # also g1, bolt, or my_robot.toml

The loop, once per 1 ms control tick: observe the state -> set the task references ->
solve the QP -> send the torques -> step the simulator.
"""

from __future__ import annotations

import logging
import sys
import time

import numpy as np

from harness.cli import add_plant_arguments, finite_float, nonnegative_float, parser, plant_draw, plant_options, positive_float
from harness.recorder import TimeSeries
from harness.results import RunGuard, WallClock, exit_status, finish, finish_early, release_folder, run_dir
from harness.episode import contact_arrows

FALL_HEIGHT_FRACTION = 0.7  # pelvis below 70 % of its standing height: fallen
FALL_TILT_DEG = 45.0
DIRECTIONS = {"x": (1, 0), "-x": (-1, 0), "y": (0, 1), "-y": (0, -1)}


def com_profile(t: float, start: float, depth: float, period: float = 4.0) -> tuple[float, float, float]:
    """COM height offset, rate and acceleration: down by ``depth`` and back, cosine in ``period`` s."""
    if depth == 0.0 or not start <= t <= start + period:
        return 0.0, 0.0, 0.0
    w = 2 * np.pi / period
    s = t - start
    return -depth / 2 * (1 - np.cos(w * s)), -depth / 2 * w * np.sin(w * s), -depth / 2 * w**2 * np.cos(w * s)


def tilt_deg(q: np.ndarray) -> float:
    """Angle between the base z axis and the world vertical, degrees (q: Pinocchio (nq,))."""
    x, y = q[3], q[4]  # R[2, 2] = 1 - 2 (x^2 + y^2) for the unit quaternion (x, y, z, w)
    return float(np.degrees(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0))))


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
    import robots

    try:
        desc = robots.nominal_description(name)
    except (ValueError, FileNotFoundError) as err:  # robots.SpecError is a ValueError
        p.error(f"--robot {name}: {err}")
    if len(desc.contacts) < 3:
        p.error(f"--robot {name}: its {len(desc.contacts)} contact point(s) span no support area, so it cannot stand "
                f"still; step in place with examples/walk.py --robot {name}")


def main(argv: list[str] | None = None) -> dict:
    p = parser("stand", __doc__.splitlines()[0], robots=("cassie", "g1", "bolt", "go2"), default_duration=10.0,
               spec_files=True)
    p.add_argument("--push", type=nonnegative_float, default=0.0, help="horizontal push on the pelvis, N")
    p.add_argument("--push-direction", default="x", choices=sorted(DIRECTIONS))
    p.add_argument("--push-at", type=nonnegative_float, default=2.0, help="push start, s")
    p.add_argument("--push-for", type=positive_float, default=0.5, help="push duration, s")
    p.add_argument("--dip", type=finite_float, default=0.0, help="lower the COM by this much and raise it back, m")
    p.add_argument("--dip-at", type=nonnegative_float, default=1.0, help="start of the COM dip, s")
    add_plant_arguments(p)
    args = p.parse_args(argv)
    check_robot(args.robot, p)
    draw = plant_draw(args, p)
    user_plant = plant_options(args, p)
    if args.push > 5000.0:
        p.error(f"--push must be <= 5000 N, got {args.push:g}")
    if not 0 <= args.dip < 0.4:
        p.error(f"--dip must be in [0, 0.4) m, got {args.dip:g}")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = run_dir(args)
    np.random.seed(args.seed)
    head = {"robot": args.robot, "backend": args.backend, "argv": argv or sys.argv[1:]}
    try:
        return run(args, out, head, draw, user_plant)
    finally:
        release_folder(out)  # (done by finish; again here in case a bug escaped before it)


def run(args, out: str, head: dict, draw, user_plant) -> dict:
    """Load the models, stand, write the results (whatever stops the run)."""
    from tqdm import tqdm

    import backends
    import robots
    from wbc import WholeBodyController

    sim = viewer = None
    series = TimeSeries()
    clock = WallClock()
    fell = False
    timing = {"pinocchio": [], "assemble": [], "solve": [], "sim": []}
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        robot = robots.load(args.robot)  # the controller's model
        sim = backends.make(args.backend, robots.load(args.robot, plant=draw) if draw else robot, **user_plant)
        ctrl = WholeBodyController(robot)
        q0 = ctrl.equilibrium_configuration(robot.q_stand)  # springs loaded as at rest
        sim.reset(q0)
        ctrl.reset_references(q0)
        direction = np.array([*DIRECTIONS[args.push_direction], 0.0])
        push = backends.pulse(args.push * direction, args.push_at, args.push_for)
        sim.set_external_force(push)
        if args.viz:
            import viz

            viewer = viz.open_viewer(robot, args.viz)
        com0 = ctrl.com.target.copy()
        z0 = q0[2]
        ticks = int(round(args.duration / sim.control_dt))
        clock = WallClock()
        guard.running(f"running {args.robot}/{args.backend}: {ticks} ticks ({args.duration:g} s) -> {out}")
        for _ in tqdm(range(ticks), desc=f"stand {args.robot}/{args.backend}", leave=False, mininterval=1.0,
                      disable=None):
            guard.check()  # SIGINT/SIGTERM: stop here, between whole ticks
            state = sim.measured_state()                                   # observe
            dz, dvz, daz = com_profile(state.t, args.dip_at, args.dip)     # plan: COM reference
            ctrl.com.set_reference(com0 + [0, 0, dz], [0, 0, dvz], [0, 0, daz])
            res = ctrl.compute(state.q, state.v)                           # QP -> torques
            t0 = time.perf_counter()
            sim.step(res.tau)                                              # step the simulator
            t_sim = time.perf_counter() - t0
            tilt = tilt_deg(state.q)
            series.add(t=state.t, q=state.q, com=ctrl.cache.com, com_ref=com0 + [0, 0, dz],
                       height_error=state.q[2] - (z0 + dz), tilt_deg=tilt, tau=res.tau, solved=res.solved,
                       push=push(state.t))
            timing["sim"].append(t_sim)
            for k in ("pinocchio", "assemble", "solve"):
                timing[k].append(res.timings[k])
            if viewer is not None:
                viewer.update(state.t, state.q, com=ctrl.cache.com, contact_forces=contact_arrows(ctrl.cache, sim.contacts()),
                              external_force=(state.q[:3], push(state.t)))
            if state.q[2] < FALL_HEIGHT_FRACTION * z0 or tilt > FALL_TILT_DEG:
                fell = guard.fell = True
                logging.warning("robot fell at t = %.3f s (pelvis height %.3f m, tilt %.1f deg)", state.t, state.q[2], tilt)
                break
    wall = clock.elapsed()
    for closable in (sim, viewer):
        if closable is not None:
            closable.close()
    if not guard.started:
        return finish_early(out, head, guard, wall)
    arr = series.arrays()
    sim_time = float(sim.time)
    ticks = len(arr.get("t", ()))

    def stats(x):
        x = np.asarray(x) * 1e6
        return {"median_us": float(np.median(x)), "p99_us": float(np.percentile(x, 99))} if len(x) else None

    def worst(x):
        return float(np.max(x)) if ticks else None

    summary = {
        **head, "fell": fell, **guard.fields(), "sim_time_s": sim_time, "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else 0.0, "ticks": ticks, "qp_failures": int(ctrl.qp.failures),
        "qp_solved_fraction": float(np.mean(arr["solved"])) if ticks else None,
        "max_height_error_m": worst(np.abs(arr["height_error"])) if ticks else None,
        "max_tilt_deg": worst(arr["tilt_deg"]) if ticks else None,
        "max_com_tracking_error_m": worst(np.linalg.norm(arr["com"] - arr["com_ref"], axis=1)) if ticks else None,
        "push_N": args.push, "push_direction": args.push_direction, "dip_m": args.dip,
        "tick_timings": {k: stats(v[:ticks]) for k, v in timing.items()},
    }
    return finish(out, summary, series, plot)


if __name__ == "__main__":
    sys.exit(exit_status(main()))
