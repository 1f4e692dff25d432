"""Speed of the simulation backends stepping Cassie.

Prints, per backend, the real-time factor (simulated time / wall time, control_dt 1 ms,
sim_dt 0.5 ms) of

* ``zero torque``: a passive drop from standing (the robot collapses onto its shells);
* ``PD hold``: a joint PD around ``q_stand`` on the 10 motors, with ``state()`` read every
  control step (the robot still topples: PD alone cannot balance Cassie);

and the median cost of one ``state()`` call, microseconds. Each figure is the median over
``--repeats`` runs of ``--duration`` simulated seconds.

    python benchmarks/bench_backends.py [--duration 2.0] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

import backends
import robots

#: PD gains per motor kind (hip roll, hip yaw, hip pitch, knee, foot), joint side.
KP = np.array([400.0, 400.0, 600.0, 600.0, 100.0] * 2)
KD = np.array([10.0, 10.0, 15.0, 15.0, 2.0] * 2)

CONFIGS = (
    ("mujoco", {}),
    ("pybullet", {}),                       # armature as a fixed rotor bank (default)
    ("pybullet", {"armature": "pairs"}),    # armature as rotor pairs on the robot: about 2x the bank's step
    ("pybullet", {"armature": "none"}),     # no armature: faster, 35 mrad off MuJoCo in 0.1 s
)


def label(name: str, options: dict) -> str:
    return name + "".join(f" {k}={v}" for k, v in options.items())


def rtf_zero(sim: backends.Backend, duration: float) -> float:
    sim.reset()
    tau = np.zeros(sim.nu)
    n = int(round(duration / sim.control_dt))
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step(tau)
    return n * sim.control_dt / (time.perf_counter() - t0)


def rtf_pd(sim: backends.Backend, robot: robots.RobotModel, duration: float) -> float:
    sim.reset()
    iq = np.array([robot.joint_q_index(j) for j in robot.actuated_joints])
    iv = robot.actuated_v_indices
    q_ref = robot.q_stand[iq]
    n = int(round(duration / sim.control_dt))
    t0 = time.perf_counter()
    for _ in range(n):
        s = sim.state()
        sim.step(KP * (q_ref - s.q[iq]) - KD * s.v[iv])
    return n * sim.control_dt / (time.perf_counter() - t0)


def state_cost_us(sim: backends.Backend, calls: int = 2000) -> float:
    sim.reset()
    for _ in range(20):
        sim.step(np.zeros(sim.nu))
    times = []
    for _ in range(calls):
        t0 = time.perf_counter_ns()
        sim.state()
        times.append(time.perf_counter_ns() - t0)
    return statistics.median(times) / 1e3


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs per figure (median)")
    args = ap.parse_args(argv)
    robot = robots.load("cassie")
    print(f"Cassie ({robot.total_mass:.2f} kg), control_dt 1 ms, sim_dt 0.5 ms, {args.duration:g} s runs, "
          f"median of {args.repeats}; {os.cpu_count()} CPUs")
    print(f"{'backend':<28} {'RTF zero torque':>16} {'RTF PD hold':>12} {'state() us':>11}")
    for name, options in CONFIGS:
        with backends.make(name, robot, **options) as sim:
            zero = statistics.median(rtf_zero(sim, args.duration) for _ in range(args.repeats))
            pd = statistics.median(rtf_pd(sim, robot, args.duration) for _ in range(args.repeats))
            cost = statistics.median(state_cost_us(sim) for _ in range(args.repeats))
        print(f"{label(name, options):<28} {zero:>16.2f} {pd:>12.2f} {cost:>11.1f}")


if __name__ == "__main__":
    main()
