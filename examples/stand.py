"""Stand and balance with the whole-body QP: hold, push, or lower and raise the COM.

    python examples/stand.py --robot cassie --backend mujoco --duration 20
    python examples/stand.py --push 40 --push-direction y          # 40 N sideways for 0.5 s
    python examples/stand.py --dip 0.15 --duration 6               # COM down 15 cm and back in 4 s

The loop, once per 1 ms control tick: observe the state -> set the task references ->
solve the QP -> send the torques -> step the simulator.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from tqdm import tqdm

import backends
import robots
from common import (TimeSeries, WallClock, add_plant_arguments, contact_arrows, finish, parser, plant_draw,
                    plant_options, run_dir)
from wbc import WholeBodyController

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


def main(argv: list[str] | None = None) -> dict:
    p = parser("stand", __doc__.splitlines()[0], robots=("cassie", "g1"), default_duration=10.0)
    p.add_argument("--push", type=float, default=0.0, help="horizontal push on the pelvis, N")
    p.add_argument("--push-direction", default="x", choices=sorted(DIRECTIONS))
    p.add_argument("--push-at", type=float, default=2.0, help="push start, s")
    p.add_argument("--push-for", type=float, default=0.5, help="push duration, s")
    p.add_argument("--dip", type=float, default=0.0, help="lower the COM by this much and raise it back, m")
    p.add_argument("--dip-at", type=float, default=1.0, help="start of the COM dip, s")
    add_plant_arguments(p)
    args = p.parse_args(argv)
    draw = plant_draw(args, p)
    user_plant = plant_options(args, p)
    if args.push < 0 or args.push_for <= 0:
        p.error(f"--push must be >= 0 and --push-for > 0, got {args.push} and {args.push_for}")
    if not 0 <= args.dip < 0.4:
        p.error(f"--dip must be in [0, 0.4) m, got {args.dip}")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = run_dir(args)
    np.random.seed(args.seed)

    robot = robots.load(args.robot)  # the controller's model
    sim = backends.make(args.backend, robots.load(args.robot, plant=draw) if draw else robot, **user_plant)
    ctrl = WholeBodyController(robot)
    q0 = ctrl.equilibrium_configuration(robot.q_stand)  # springs loaded as at rest
    sim.reset(q0)
    ctrl.reset_references(q0)
    direction = np.array([*DIRECTIONS[args.push_direction], 0.0])
    push = backends.pulse(args.push * direction, args.push_at, args.push_for)
    sim.set_external_force(push)
    viewer = None
    if args.viz:
        import viz

        viewer = viz.open_viewer(robot, args.viz)

    com0 = ctrl.com.target.copy()
    z0 = q0[2]
    series = TimeSeries()
    ticks = int(round(args.duration / sim.control_dt))
    clock = WallClock()
    fell = False
    timing = {"pinocchio": [], "assemble": [], "solve": [], "sim": []}
    for _ in tqdm(range(ticks), desc=f"stand {args.robot}/{args.backend}", leave=False, mininterval=1.0):
        state = sim.measured_state()                                   # observe
        dz, dvz, daz = com_profile(state.t, args.dip_at, args.dip)     # plan: COM reference
        ctrl.com.set_reference(com0 + [0, 0, dz], [0, 0, dvz], [0, 0, daz])
        res = ctrl.compute(state.q, state.v)                           # QP -> torques
        t0 = time.perf_counter()
        sim.step(res.tau)                                              # step the simulator
        timing["sim"].append(time.perf_counter() - t0)
        for k in ("pinocchio", "assemble", "solve"):
            timing[k].append(res.timings[k])
        tilt = tilt_deg(state.q)
        series.add(t=state.t, q=state.q, com=ctrl.cache.com, com_ref=com0 + [0, 0, dz],
                   height_error=state.q[2] - (z0 + dz), tilt_deg=tilt, tau=res.tau, solved=res.solved,
                   push=push(state.t))
        if viewer is not None:
            viewer.update(state.t, state.q, com=ctrl.cache.com, contact_forces=contact_arrows(ctrl.cache, sim.contacts()),
                          external_force=(state.q[:3], push(state.t)))
        if state.q[2] < FALL_HEIGHT_FRACTION * z0 or tilt > FALL_TILT_DEG:
            fell = True
            logging.warning("robot fell at t = %.3f s (pelvis height %.3f m, tilt %.1f deg)", state.t, state.q[2], tilt)
            break
    wall = clock.elapsed()
    arr = series.arrays()
    sim_time = float(sim.time)

    def stats(x):
        x = np.asarray(x) * 1e6
        return {"median_us": float(np.median(x)), "p99_us": float(np.percentile(x, 99))}

    summary = {
        "robot": args.robot, "backend": args.backend, "fell": fell, "sim_time_s": sim_time, "wall_time_s": wall,
        "realtime_factor": sim_time / wall, "ticks": len(arr["t"]), "qp_failures": int(ctrl.qp.failures),
        "qp_solved_fraction": float(np.mean(arr["solved"])),
        "max_height_error_m": float(np.abs(arr["height_error"]).max()),
        "max_tilt_deg": float(arr["tilt_deg"].max()),
        "max_com_tracking_error_m": float(np.linalg.norm(arr["com"] - arr["com_ref"], axis=1).max()),
        "push_N": args.push, "push_direction": args.push_direction, "dip_m": args.dip,
        "tick_timings": {k: stats(v) for k, v in timing.items()},
    }
    sim.close()
    if viewer is not None:
        viewer.close()
    return finish(out, summary, series, plot)


if __name__ == "__main__":
    main()
