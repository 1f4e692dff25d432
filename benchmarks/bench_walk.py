"""Closed-loop walking speed: the split of one tick, per engine, and the issue-24 ratios.

    python benchmarks/bench_walk.py [--seconds 10] [--backends pybullet mujoco]

Cassie walks E1 (harness's Cassie gait and plateaus, the standing one shortened to 1 s, the
command rate-limited at 0.5 m/s^2) with the adaptive state-tracking controller (1 kHz
control, 2 kHz physics) through :class:`harness.episode.Episode`, recorded by
:func:`harness.recorder.record_tick` as ``examples/walk.py`` records. Every figure is
thread CPU time (``time.thread_time``) of walking ticks only (after settle and launch), in
microseconds, so a loaded machine inflates them less than wall time.

Parts of a tick: ``read`` (``Episode.tick`` less the controller and the step: measured
state, contacts, foot forces, command), the controller (``update``: ``pinocchio``,
``planner``, ``frames`` (FrameSet Jacobians), ``assemble`` (the rest of the QP assembly),
``solve`` (the ProxQP call), ``expand`` (torques from the reduced solution) and
``ctrl-other`` (what the QP's timings leave: telemetry, result), ``sim`` (``backend.step``)
and ``record`` (the true state after the step, the plant COM and one row of every column).
``touchdown`` ticks (a step ended) are shown apart.

The last line (MuJoCo), all from one run::

    tick/solve R1 loop/physics R2 p99/median R3 rtf R4 loop/floor R5

* R1: median controller tick over the median bare, warm-started ProxQP solve (``update``
  + ``solve``, the controller's settings) of the same QPs (each solved right after its tick
  by a separate ProxQP instance, so that both see the same machine load);
* R2: median whole tick (read + controller + sim + record) over the median of two bare
  ``mj_step`` calls of the same model from the same physics states (each replayed right
  after its tick on a scratch MjData);
* R3: p99 over median of the whole tick;
* R4: simulated time per CPU second of the closed loop (sum of whole-tick CPU times);
* R5: median whole tick over the floor, the median bare solve (R1's) plus the median bare
  physics (R2's): what the loop costs beyond the two calls it cannot do without.

For PyBullet (no cheap state replay) the line gives the share of ``sim`` in the tick.

The first line names the ProxSuite build (``wbc.solvers.load_proxqp``): the portable one by
default, for runs that repeat bit for bit; ``STEPWISE_PROXSUITE=native python
benchmarks/bench_walk.py`` times ProxSuite's own AVX2 choice (2026-12-17, loaded machine,
runs one after the other: bare solve median 299 us native against 372-387 us portable, the
solve 15 % of the tick).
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
from harness.commands import VelocityProfile, parse_profile  # noqa: E402
from harness.episode import Episode  # noqa: E402
from harness.recorder import TimeSeries, record_tick  # noqa: E402
from walking import WalkingController  # noqa: E402
from walking.gaits import gait, walking_config  # noqa: E402

STAND = 1.0  # s: E1's standing plateau, shortened (the benchmark is about walking)
ACCEL = 0.5  # m/s^2: the command's rate limit (examples/walk.py's default)

QP_PARTS = ("pinocchio", "planner", "frames", "assemble", "solve", "expand")
PARTS = ("read",) + QP_PARTS + ("ctrl-other", "sim", "record")
clock = time.thread_time


class TimedController:
    """The walking controller, its ``update`` timed (thread CPU time, s in ``last``)."""

    def __init__(self, walker) -> None:
        self.walker = walker
        self.needs_foot_force = getattr(walker, "needs_foot_force", True)
        self.last = 0.0

    def __getattr__(self, name: str):
        return getattr(self.walker, name)

    def update(self, *args, **kwargs):
        c0 = clock()
        out = self.walker.update(*args, **kwargs)
        self.last = clock() - c0
        return out


class TimedBackend:
    """The engine, its ``step`` timed (thread CPU time, s in ``last``); for MuJoCo, the
    physics state before the step and the controls after it kept in ``before`` / ``ctrl``
    while ``armed`` (for the bare replay)."""

    def __init__(self, backend) -> None:
        self.backend = backend
        self.armed = False
        self.before: tuple | None = None
        self.last = 0.0
        self.own = 0.0  # CPU time of the copies for the replay in the last step, s (subtracted from read)

    def __getattr__(self, name: str):
        return getattr(self.backend, name)

    def step(self, tau) -> None:
        keep = self.armed and self.backend.name == "mujoco"
        c_in = clock()
        if keep:  # outside the timed part
            d = self.backend.data
            before = (d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy(), d.act.copy(), d.time)
        c0 = clock()
        self.backend.step(tau)
        c1 = clock()
        self.last = c1 - c0
        self.before = before + (self.backend.data.ctrl.copy(),) if keep else None
        self.own = (c0 - c_in) + (clock() - c1)  # the benchmark's own copies: not the loop's


class BareSolver:
    """ProxQP alone on the controller's QPs, one per tick (update + solve, warm-started from its
    own previous solution, the controller's settings), timed right after the tick that built
    it, so that both see the same machine load."""

    def __init__(self, solver) -> None:
        from proxsuite import proxqp

        self._proxqp, self._solver, self._qp = proxqp, solver, None
        warm_mu = getattr(solver.settings, "warm_mu", None)
        self._mu = {} if warm_mu is None else {"mu_eq": warm_mu[0], "mu_in": warm_mu[1]}
        self.not_solved = 0

    def solve(self, H, g, A, b, C, l, u) -> float | None:
        """Thread CPU time (s) of one warm-started solve (None: the first, the initialisation)."""
        pq = self._proxqp
        if self._qp is None:
            self._qp = pq.dense.QP(H.shape[0], A.shape[0], C.shape[0], False, pq.dense.HessianType.Dense)
            self._solver._configure(self._qp)
            self._qp.init(H, g, A, b, C, l, u)
            self._qp.solve()
            self._qp.settings.initial_guess = pq.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
            return None
        c0 = clock()
        self._qp.update(H, g, A, b, C, l, u, update_preconditioner=False, **self._mu)
        self._qp.solve()
        dt = clock() - c0
        if self._qp.results.info.status != pq.QPSolverOutput.PROXQP_SOLVED:
            self.not_solved += 1  # restarted cold next time (as the controller retries), so one stall stays one
            self._qp = None
        return dt


class BarePhysics:
    """``substeps`` bare ``mj_step`` calls of the same model from a tick's physics state, on a
    scratch MjData, timed right after that tick."""

    def __init__(self, model, substeps: int) -> None:
        import mujoco

        self._mj, self.model, self.data, self.substeps = mujoco, model, mujoco.MjData(model), substeps

    def step(self, qpos, qvel, warm, act, t, ctrl) -> float:
        d, m, mj_step = self.data, self.model, self._mj.mj_step
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.act[:], d.ctrl[:] = qpos, qvel, warm, act, ctrl
        d.time = t
        c0 = clock()
        for _ in range(self.substeps):
            mj_step(m, d)
        return clock() - c0


def run(backend: str, seconds: float) -> dict:
    """One closed loop through :class:`harness.episode.Episode`: per-tick part times (us) of
    the walking ticks, with each walking tick's bare solve and (MuJoCo) bare physics."""
    robot = robots.load("cassie")
    cfg = walking_config("cassie")
    walker = WalkingController(robot, cfg)
    sim = backends.make(backend, robot)
    sim.reset(walker.equilibrium_configuration(robot.q_stand))
    walk_start = cfg.settle_time + cfg.launch_time
    plateaus = [(0.0, 0.0, STAND), *parse_profile(gait("cassie").profile)[1:]]
    command = VelocityProfile(plateaus, walk_start, ACCEL)
    ctrl, eng = TimedController(walker), TimedBackend(sim)
    series = TimeSeries()
    episode = Episode(robot, eng, ctrl, command, recorder=series, record=record_tick)
    qp = walker.wbc.qp
    substeps = int(round(sim.control_dt / sim.sim_dt))
    bare_qp = BareSolver(qp.solver)
    bare_mj = BarePhysics(sim.model, substeps) if backend == "mujoco" else None
    ticks = int(round(seconds / sim.control_dt))
    times = {k: np.full(ticks, np.nan) for k in PARTS + ("bare-solve", "bare-physics")}
    walking = np.zeros(ticks, dtype=bool)
    touchdown = np.zeros(ticks, dtype=bool)
    t_ctrl = np.zeros(ticks)
    retries0 = getattr(qp.solver, "cold_retries", 0)
    for i in range(ticks):
        c0 = clock()
        tick = episode.tick()
        c1 = clock()
        record_tick(series, tick)
        c2 = clock()
        walking[i] = tick.t >= walk_start
        eng.armed = bool(walking[i]) or tick.t >= walk_start - 2 * sim.control_dt  # the next step's state
        if walking[i]:  # the bare references, outside the timed parts
            dt = bare_qp.solve(*qp.problem()[:7])
            times["bare-solve"][i] = np.nan if dt is None else dt
            if bare_mj is not None and eng.before is not None:
                times["bare-physics"][i] = bare_mj.step(*eng.before)
        touchdown[i] = bool(tick.telemetry.steps)
        tm = tick.output.timings
        t_ctrl[i] = ctrl.last
        times["read"][i] = (c1 - c0) - ctrl.last - eng.last - eng.own
        for k in QP_PARTS:
            times[k][i] = tm.get(k, 0.0)
        times["assemble"][i] -= tm.get("frames", 0.0)
        times["ctrl-other"][i] = ctrl.last - sum(tm.get(k, 0.0) for k in ("pinocchio", "planner", "assemble",
                                                                            "solve", "expand"))
        times["sim"][i] = eng.last
        times["record"][i] = c2 - c1
    out = {k: v[walking] * 1e6 for k, v in times.items()}
    for k in ("bare-solve", "bare-physics"):
        out[k] = out[k][np.isfinite(out[k])]
    out["ctrl"] = t_ctrl[walking] * 1e6
    out["tick"] = out["read"] + out["ctrl"] + out["sim"] + out["record"]
    out.update(touchdown=touchdown[walking], substeps=substeps, control_dt=sim.control_dt,
               steps=len(episode.steps), fell=bool(walker.cache.com[2] < 0.5), failures=qp.failures,
               cold_retries=getattr(qp.solver, "cold_retries", 0) - retries0, bare_not_solved=bare_qp.not_solved)
    sim.close()
    return out


def report(name: str, r: dict) -> None:
    td = r["touchdown"]
    print(f"{name}: {len(td)} walking ticks ({td.sum()} touchdowns), {r['steps']} steps, fell {r['fell']}, "
          f"QP failures {r['failures']}, cold retries {r['cold_retries']}")
    print(f"{'part':12s} {'median us':>10s} {'p99 us':>10s} {'touchdown':>10s} {'share':>7s}")
    total = np.median(r["tick"])
    for k in PARTS + ("ctrl", "tick"):
        x = r[k]
        tdm = np.median(x[td]) if td.any() else float("nan")
        print(f"{k:12s} {np.median(x):10.1f} {np.percentile(x, 99):10.1f} {tdm:10.1f} "
              f"{np.median(x) / total * 100:6.1f}%")
    print(f"{'':12s} tick max {r['tick'].max():.0f} us, controller max {r['ctrl'].max():.0f} us")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per engine (settle and launch: 1.5)")
    p.add_argument("--backends", nargs="+", default=["pybullet", "mujoco"], choices=["mujoco", "pybullet"])
    args = p.parse_args()
    logging.basicConfig(level=logging.ERROR)
    from wbc.solvers import BUILD_ENV, proxsuite_build

    print(f"ProxSuite build: {proxsuite_build()} ({BUILD_ENV}=native for ProxSuite's own, vectorised choice: "
          "faster solves, not bit-for-bit repeatable)")
    last = None
    for b in sorted(args.backends, key=lambda x: x == "mujoco"):  # MuJoCo last: the final line is its
        r = run(b, args.seconds)
        report(b, r)
        solve = r["bare-solve"]
        r1 = np.median(r["ctrl"]) / np.median(solve)
        r3 = np.percentile(r["tick"], 99) / np.median(r["tick"])
        r4 = r["control_dt"] * len(r["tick"]) / (r["tick"].sum() * 1e-6)
        print(f"{b}: bare ProxQP solve of the {len(solve)} QPs: median {np.median(solve):.1f} us, "
              f"p99 {np.percentile(solve, 99):.1f} us, max {solve.max():.0f} us, not solved {r['bare_not_solved']}")
        if b == "mujoco":
            phys = r["bare-physics"]
            r2 = np.median(r["tick"]) / np.median(phys)
            print(f"mujoco: bare physics ({r['substeps']} mj_step) median {np.median(phys):.1f} us, "
                  f"sim share of the tick {np.median(r['sim']) / np.median(r['tick']) * 100:.0f}%")
            r5 = np.median(r["tick"]) / (np.median(solve) + np.median(phys))
            print(f"mujoco: floor (bare solve + bare physics) {np.median(solve) + np.median(phys):.1f} us")
            last = f"tick/solve {r1:.2f} loop/physics {r2:.2f} p99/median {r3:.2f} rtf {r4:.2f} loop/floor {r5:.2f}"
        else:
            share = np.median(r["sim"]) / np.median(r["tick"])
            print(f"{b}: tick/solve {r1:.2f} loop/sim {1 / share:.2f} (sim share {share * 100:.0f}%) "
                  f"p99/median {r3:.2f} rtf {r4:.2f}")
        print()
    if last is not None:
        print(last)


if __name__ == "__main__":
    main()
