"""Closed-loop walking speed: real-time factor per engine and the split of one tick.

    python benchmarks/bench_walk.py [--seconds 8] [--backends mujoco pybullet]

Cassie steps at 0.5 m/s with the adaptive state-tracking controller (1 kHz control,
2 kHz physics). Prints medians and p99 (microseconds) of Pinocchio terms, planner (gait,
S2S step, references), QP assembly, ProxQP solve and the simulator step, and the
closed-loop real-time factor. Figures are machine-dependent: compare within one run.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy: a 1 kHz loop runs on one thread

import argparse  # noqa: E402
import logging  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import backends  # noqa: E402
import robots  # noqa: E402
from wbc.walking import WalkingConfig, WalkingController  # noqa: E402

PARTS = ("pinocchio", "planner", "assemble", "solve", "sim")


def run(backend: str, seconds: float) -> dict[str, np.ndarray | float]:
    robot = robots.load("cassie")
    sim = backends.make(backend, robot)
    walker = WalkingController(robot, WalkingConfig(controller="adaptive-state"))
    sim.reset(walker.wbc.equilibrium_configuration(robot.q_stand))
    walk_start = walker.config.settle_time + walker.config.launch_time
    times: dict[str, list[float]] = {k: [] for k in PARTS}
    ctrl_cpu: list[float] = []
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    for _ in range(int(seconds / sim.control_dt)):
        s = sim.measured_state()
        contacts = sim.contacts()
        force = {f: sum(contacts[c].normal_force for c in names) for f, names in robot.feet.items()}
        c0 = time.thread_time()
        res = walker.update(s.t, s.q, s.v, force, (0.5 if s.t > walk_start + 0.5 else 0.0, 0.0))
        c1 = time.thread_time()
        t0 = time.perf_counter()
        sim.step(res.tau)
        if s.t > walk_start:  # walking ticks only
            times["sim"].append(time.perf_counter() - t0)
            ctrl_cpu.append(c1 - c0)
            for k in ("pinocchio", "planner", "assemble", "solve"):
                times[k].append(res.timings[k])
    wall = time.perf_counter() - wall0
    cpu = time.process_time() - cpu0
    sim.close()
    out: dict = {k: np.array(v) * 1e6 for k, v in times.items()}
    out["ctrl_cpu"] = np.array(ctrl_cpu) * 1e6
    out["rtf"] = sim.time / wall
    out["rtf_cpu"] = sim.time / cpu
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--backends", nargs="+", default=["mujoco", "pybullet"])
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    print(f"{'backend':10s} {'part':10s} {'median us':>10s} {'p99 us':>10s}")
    for b in args.backends:
        r = run(b, args.seconds)
        total = sum(r[k] for k in PARTS)
        for k in PARTS:
            print(f"{b:10s} {k:10s} {np.median(r[k]):10.1f} {np.percentile(r[k], 99):10.1f}")
        print(f"{b:10s} {'tick':10s} {np.median(total):10.1f} {np.percentile(total, 99):10.1f}")
        print(f"{b:10s} controller tick (thread CPU): median {np.median(r['ctrl_cpu']):.1f} us, "
              f"max {r['ctrl_cpu'].max():.1f} us (touchdowns included)")
        print(f"{b:10s} closed-loop real-time factor {r['rtf']:.2f}x wall, {r['rtf_cpu']:.2f}x per CPU second "
              f"(sim time / process CPU time: the one-core figure on a loaded machine; whole run incl. start-up)")


if __name__ == "__main__":
    main()
