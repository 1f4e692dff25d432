"""PyBullet's cost per control tick: the physics alone and inside the walking loop.

    python benchmarks/bench_pybullet.py [--seconds 6] [--zero-seconds 2] [--controller adaptive-state]
                                        [--solver-iterations N] [--armature rotors|none]

Two runs of Cassie on the PyBullet backend (1 kHz control, 2 kHz physics), both timed in thread
CPU time (``time.thread_time``, microseconds), so that a loaded machine inflates them less than
wall time:

* ``zero torque``: a passive drop from the standing configuration (zero torques for
  ``--zero-seconds``): ``backend.step`` per control tick, and the part of it spent inside
  ``pybullet.stepSimulation`` (its calls timed one by one);
* ``walking``: E1 (the harness's Cassie gait and plateaus, standing shortened to 1 s, the command
  rate-limited at 0.5 m/s^2) with ``--controller`` through :class:`harness.episode.Episode`,
  recorded as ``examples/walk.py`` records, for ``--seconds`` simulated seconds; per walking
  tick (after settle and launch): the whole tick, ``backend.step``, ``stepSimulation`` inside
  it, and the engine state read (``_engine_state``, once per tick).

The engine's load is printed too: links, user constraints, collision shapes and the median
number of contact points per tick. The last line, all from one run::

    physics_us Z walk_physics_us W tick_us T rtf R

* Z: median ``backend.step`` of a zero-torque tick (two physics substeps);
* W: median ``backend.step`` of a walking tick;
* T: median whole walking tick (measured state, controller, step, record);
* R: simulated time per CPU second of the walking loop (sum of whole-tick CPU times).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before numpy: a 1 kHz loop runs on one thread

import argparse  # noqa: E402
import logging  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import pybullet as pb  # noqa: E402

import backends  # noqa: E402
import robots  # noqa: E402
from harness.commands import VelocityProfile, parse_profile  # noqa: E402
from harness.episode import Episode  # noqa: E402
from harness.recorder import TimeSeries, record_tick  # noqa: E402
from walking import make_walking_controller  # noqa: E402
from walking.gaits import gait, walking_config  # noqa: E402

STAND = 1.0  # s: E1's standing plateau, shortened (the benchmark is about walking)
ACCEL = 0.5  # m/s^2: the command's rate limit (examples/walk.py's default)
clock = time.thread_time


class StepSimulationTimer:
    """``pybullet.stepSimulation`` replaced by a timed call while installed (thread CPU time, s)."""

    def __init__(self) -> None:
        self._orig = pb.stepSimulation
        self.total = 0.0
        self.calls = 0

    def __enter__(self) -> "StepSimulationTimer":
        orig = self._orig

        def timed(*args, **kwargs):
            c0 = clock()
            out = orig(*args, **kwargs)
            self.total += clock() - c0
            self.calls += 1
            return out

        pb.stepSimulation = timed
        return self

    def __exit__(self, *exc) -> None:
        pb.stepSimulation = self._orig

    def take(self) -> float:
        """Time since the last take, s."""
        t, self.total = self.total, 0.0
        return t


class TimedBackend:
    """The engine, its ``step`` and ``_engine_state`` timed (thread CPU time, s)."""

    def __init__(self, backend) -> None:
        self.backend = backend
        self.last_step = 0.0
        self.read = 0.0
        orig = backend._engine_state

        def timed_state():
            c0 = clock()
            out = orig()
            self.read += clock() - c0
            return out

        backend._engine_state = timed_state

    def __getattr__(self, name: str):
        return getattr(self.backend, name)

    def step(self, tau) -> None:
        c0 = clock()
        self.backend.step(tau)
        self.last_step = clock() - c0


def engine_load(sim) -> dict:
    """Links, user constraints and collision shapes of the backend's PyBullet world."""
    cid, body = sim.client, sim.body
    n = pb.getNumJoints(body, physicsClientId=cid)
    shapes = sum(len(pb.getCollisionShapeData(body, i, physicsClientId=cid)) for i in range(-1, n))
    return {"links": n + 1, "constraints": pb.getNumConstraints(physicsClientId=cid), "shapes": shapes}


def contact_count(sim) -> int:
    return len(pb.getContactPoints(bodyA=sim.body, physicsClientId=sim.client))


def zero_torque(robot, q0, seconds: float, options: dict, timer: StepSimulationTimer) -> dict:
    sim = backends.make("pybullet", robot, **options)
    sim.reset(q0)
    tau = np.zeros(sim.nu)
    ticks = int(round(seconds / sim.control_dt))
    step, phys, contacts = np.zeros(ticks), np.zeros(ticks), np.zeros(ticks, dtype=int)
    timer.take()
    for i in range(ticks):
        c0 = clock()
        sim.step(tau)
        step[i] = clock() - c0
        phys[i] = timer.take()
        contacts[i] = contact_count(sim)
    load = engine_load(sim)
    sim.close()
    return {"step": step * 1e6, "phys": phys * 1e6, "contacts": contacts, **load}


def walking(robot, controller: str, seconds: float, options: dict, timer: StepSimulationTimer) -> dict:
    cfg = walking_config("cassie", controller=controller)
    walker = make_walking_controller(robot, cfg)
    sim = backends.make("pybullet", robot, **options)
    sim.reset(walker.equilibrium_configuration(robot.q_stand))
    walk_start = cfg.settle_time + cfg.launch_time
    plateaus = [(0.0, 0.0, STAND), *parse_profile(gait("cassie").profile)[1:]]
    eng = TimedBackend(sim)
    series = TimeSeries()
    episode = Episode(robot, eng, walker, VelocityProfile(plateaus, walk_start, ACCEL), recorder=series,
                      record=record_tick)
    ticks = int(round(seconds / sim.control_dt))
    cols = {k: np.zeros(ticks) for k in ("tick", "step", "phys", "read")}
    walk = np.zeros(ticks, dtype=bool)
    contacts = np.zeros(ticks, dtype=int)
    timer.take()
    for i in range(ticks):
        eng.read = 0.0
        c0 = clock()
        tick = episode.tick()
        record_tick(series, tick)
        cols["tick"][i] = clock() - c0
        cols["step"][i] = eng.last_step
        cols["phys"][i] = timer.take()
        cols["read"][i] = eng.read
        walk[i] = tick.t >= walk_start
        contacts[i] = contact_count(sim)
    out = {k: v[walk] * 1e6 for k, v in cols.items()}
    out.update(contacts=contacts[walk], control_dt=sim.control_dt, steps=len(episode.steps),
               fell=bool(walker.cache.com[2] < 0.5), failures=walker.wbc.qp.failures)
    sim.close()
    return out


def row(name: str, x: np.ndarray, total: float) -> str:
    return f"{name:14s} {np.median(x):10.1f} {np.percentile(x, 99):10.1f} {np.median(x) / total * 100:6.1f}%"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=6.0, help="simulated seconds of walking (settle and launch: 1.5)")
    p.add_argument("--zero-seconds", type=float, default=2.0, help="simulated seconds of the zero-torque drop")
    p.add_argument("--controller", default="adaptive-state", choices=["hlip", "adaptive-state", "adaptive-output"])
    p.add_argument("--solver-iterations", type=int, default=None, help="engine option (default: the backend's)")
    p.add_argument("--armature", choices=["rotors", "none"], default=None, help="engine option (default: the backend's)")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    options = {k: v for k, v in (("solver_iterations", args.solver_iterations), ("armature", args.armature))
               if v is not None}
    robot = robots.load("cassie")
    q0 = make_walking_controller(robot, walking_config("cassie")).equilibrium_configuration(robot.q_stand)
    print(f"PyBullet {pb.getAPIVersion()}, Cassie, options {options or 'default'}, thread CPU time, us")
    with StepSimulationTimer() as timer:
        z = zero_torque(robot, q0, args.zero_seconds, options, timer)
        w = walking(robot, args.controller, args.seconds, options, timer)
    print(f"engine: {z['links']} links, {z['constraints']} user constraints, {z['shapes']} collision shapes")
    print(f"zero torque ({len(z['step'])} ticks): step median {np.median(z['step']):.1f} p99 "
          f"{np.percentile(z['step'], 99):.1f}, stepSimulation {np.median(z['phys']):.1f}, "
          f"contact points median {np.median(z['contacts']):.0f}")
    print(f"walking {args.controller} ({len(w['tick'])} ticks, {w['steps']} steps, fell {w['fell']}, "
          f"QP failures {w['failures']}), contact points median {np.median(w['contacts']):.0f}")
    total = float(np.median(w["tick"]))
    print(f"{'part':14s} {'median':>10s} {'p99':>10s} {'share':>7s}")
    for name, key in (("stepSimulation", "phys"), ("backend.step", "step"), ("state read", "read"), ("tick", "tick")):
        print(row(name, w[key], total))
    rtf = w["control_dt"] * len(w["tick"]) / (w["tick"].sum() * 1e-6)
    print(f"physics_us {np.median(z['step']):.0f} walk_physics_us {np.median(w['step']):.0f} "
          f"tick_us {total:.0f} rtf {rtf:.2f}")


if __name__ == "__main__":
    main()
