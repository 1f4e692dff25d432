"""Cost of one estimator update per control tick (target <= 60 us on this machine, issue #38).

No engine: a Cassie (or ``--robot``) reading stream is synthesized (standing pose, IMU noise, the
feet alternating in contact every 0.4 s so touchdowns and lift-offs happen), and
:meth:`estimation.RobotEstimator.update` is timed per call, for each method, plus its parts
(leg kinematics, the filter, the state output) for the InEKF, compiled (numba, when installed)
and in numpy.

    python benchmarks/bench_estimator.py                # 5000 ticks, cassie
    python benchmarks/bench_estimator.py --robot go2 --ticks 3000 --repeat 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def readings(robot, n: int, rng: np.random.Generator):
    from backends.sensors import SensorReading

    feet = tuple(robot.feet)
    k = len(feet)
    q = robot.q_stand[7:]
    out = []
    for i in range(n):
        t = (i + 1) * 1e-3
        contact = np.ones(k, dtype=bool)
        if (t // 0.4) % 2:
            contact[i // 400 % k] = False
        out.append(SensorReading(t, q + rng.normal(0, 1e-4, q.size), rng.normal(0, 0.01, q.size),
                                 rng.normal(0, 0.002, 3), np.array([0, 0, 9.81]) + rng.normal(0, 0.05, 3),
                                 np.zeros(k), contact, feet))
    return out


def stats(x: list[float]) -> str:
    a = np.asarray(x) * 1e6
    return f"median {np.median(a):7.1f} us  p90 {np.percentile(a, 90):7.1f} us  p99 {np.percentile(a, 99):7.1f} us"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", default="cassie")
    p.add_argument("--ticks", type=int, default=5000)
    p.add_argument("--repeat", type=int, default=1)
    args = p.parse_args()
    if args.ticks < 10 or args.repeat < 1:
        p.error(f"--ticks must be >= 10 and --repeat >= 1, got {args.ticks}, {args.repeat}")
    import robots
    from estimation import RobotEstimator, kernels

    robot = robots.load(args.robot)
    stream = readings(robot, args.ticks, np.random.default_rng(0))
    v0 = np.zeros(robot.model.nv)
    variants = [("inekf", None), ("inekf", False), ("kf", None)]  # None: compiled if numba is installed
    for rep in range(args.repeat):
        for method, compiled in variants:
            est = RobotEstimator(robot, method, compiled=compiled)
            est.reset(robot.q_stand, v0, stream[0])
            times = []
            for r in stream[1:]:
                t0 = time.perf_counter()
                est.update(r)
                times.append(time.perf_counter() - t0)
            label = method + ("" if method == "kf" else " (numba)" if est._compiled else " (numpy)")
            print(f"[{rep}] {args.robot} {label:14s} update: {stats(times)}")
        for compiled in (True, False) if kernels.AVAILABLE else (False,):
            est = RobotEstimator(robot, "inekf", compiled=compiled)
            est.reset(robot.q_stand, v0, stream[0])
            f = est.filter
            parts: dict[str, list[float]] = ({"leg kinematics": [], "filter step": [], "state output": []} if compiled
                                             else {"leg kinematics": [], "propagate": [], "contacts": [],
                                                   "correct": [], "state output": []})
            for r in stream[1:]:
                t0 = time.perf_counter()
                feet = est.leg_kinematics(r.joint_q)
                t1 = time.perf_counter()
                if compiled:
                    f.step(r.gyro, r.accel, 1e-3, r.contact, feet)
                    t2 = t3 = t4 = time.perf_counter()
                else:
                    f.propagate(r.gyro, r.accel, 1e-3)
                    t2 = time.perf_counter()
                    f.set_contacts(r.contact, feet)
                    t3 = time.perf_counter()
                    f.correct(feet)
                    t4 = time.perf_counter()
                est._gyro = r.gyro
                est.state(r)
                t5 = time.perf_counter()
                spans = (t1 - t0, t4 - t1, t5 - t4) if compiled else (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)
                for key, dt in zip(parts, spans):
                    parts[key].append(dt)
            for key, x in parts.items():
                print(f"[{rep}]   inekf ({'numba' if compiled else 'numpy'}) {key:15s}: {stats(x)}")
    print("target: update <= 60 us per tick")


if __name__ == "__main__":
    main()
