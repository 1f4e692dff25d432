"""The closed loop of an episode: one robot, one engine, one controller, one command source.

Per control tick (:meth:`Episode.tick`): observe (the measured state; the contacts' normal
forces per foot, if the controller uses them) -> command (``command(t, dt, state)``) ->
control (``controller.update(t, q, v, foot_force, command[, velocity_bias=...])``: plan and
QP) -> torques -> step the engine. :meth:`Episode.run` repeats it for a duration, records
each tick, draws it in a viewer, and stops at a fall, at ``command.done`` or at a signal
(through a :class:`harness.results.RunGuard`, between whole ticks). :func:`run_episode`
builds an episode and runs it.

A controller is any object with ``update(t, q, v, foot_force, command, velocity_bias=None)``
and ``qp_failures``; ``needs_foot_force = False`` lets the episode skip reading the contacts.
Its result brings what the loop, the recorder and the viewer need, so that the episode knows
no concrete controller (:class:`walking.telemetry.WalkingResult`,
:class:`walking.standing.StandingResult`):

* ``tau`` (nu,) and ``solved``;
* ``telemetry``: ``com`` (3,), ``columns(tick)`` (the tick's columns, name -> value),
  ``step_columns()`` (a row of per-step columns per touchdown of the tick), ``markers(steps)``
  (what a viewer draws beside the robot, given the episode's steps so far) and, optionally,
  ``steps`` (the touchdowns of the tick);
* ``contact_positions(names)``: contact point name -> (3,) world position in the controller's
  kinematics of the tick.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from .commands import Disturbances
from .falls import FallCriteria
from .recorder import TimeSeries, record_tick
from .results import RunGuard, WallClock

log = logging.getLogger(__name__)


class Tick:
    """One control tick.

    Attributes:
        t: time of the measured state, s.
        measured: the measured :class:`backends.State` the controller saw (before the step).
        command: what the command source gave (e.g. ``(v_x, v_y, omega_z)``).
        foot_force: foot -> total normal force on its contact points, N (None: not read).
        output: the controller's result (``tau``, ``solved``, ``telemetry``).
        control_s, step_s: wall time of the controller's update and of the engine's step, s.
        state: the true state after the step (read from the engine on first access).
        contacts: the engine's contacts after the step (read on first access).
        plant_com: (3,) the plant's own COM after the step, from the engine (read on first access).
    """

    __slots__ = ("t", "measured", "command", "foot_force", "output", "control_s", "step_s", "_backend",
                 "_state", "_contacts", "_plant_com")

    def __init__(self, backend, measured, command, foot_force, output, control_s: float, step_s: float,
                 contacts=None) -> None:
        self.t = measured.t
        self.measured, self.command, self.foot_force, self.output = measured, command, foot_force, output
        self.control_s, self.step_s = control_s, step_s
        self._backend, self._state, self._contacts = backend, None, contacts
        self._plant_com = None

    @property
    def telemetry(self):
        return self.output.telemetry

    @property
    def state(self):
        if self._state is None:
            self._state = self._backend.state()
        return self._state

    @property
    def plant_com(self):
        if self._plant_com is None:
            self._plant_com = self._backend.com()
        return self._plant_com

    @property
    def contacts(self) -> dict:
        if self._contacts is None:
            self._contacts = self._backend.contacts()
        return self._contacts


def contact_arrows(output, contacts) -> dict:
    """Touching contact point -> (world position (3,), world force (3,)), for the viewer.

    Args:
        output: the controller's result of the tick (``contact_positions(names)``: positions
            in its kinematics).
        contacts: ``backend.contacts()``.
    """
    touching = [n for n, c in contacts.items() if c.active]
    where = output.contact_positions(touching)
    return {n: (where[n], contacts[n].force) for n in touching}


class Episode:
    """A closed loop, ready to tick.

    Args:
        robot: the controller's :class:`robots.RobotModel` (its feet name the contact points
            whose forces the controller gets; the viewer draws it).
        backend: the engine (reset to the start state by the caller).
        controller: see the module docstring.
        command: ``command(t, dt, state) -> command`` (:mod:`harness.commands`).
        disturbances: the pelvis force (applied now through ``backend.set_external_force``)
            and the velocity bias (given to the controller every tick).
        recorder: the time series each tick is added to (None: nothing recorded).
        record: ``record(recorder, tick)`` after every tick (default with a recorder:
            :func:`harness.recorder.record_tick`, the columns the controller's telemetry names;
            without one: none).
        fall: when the robot has fallen (None: never judged).
        viewer: a :mod:`viz` viewer each tick is drawn in (None: none).
    """

    def __init__(self, robot, backend, controller, command, disturbances: Disturbances | None = None,
                 recorder: TimeSeries | None = None, *, record: Callable[[TimeSeries, Tick], None] | None = None,
                 fall: FallCriteria | None = None, viewer=None) -> None:
        self.robot, self.backend, self.controller, self.command = robot, backend, controller, command
        self.disturbances = disturbances or Disturbances()
        self.recorder = recorder
        if record is None and recorder is not None:
            record = record_tick
        self.record = record
        self.fall = fall
        self.viewer = viewer
        self.feet = robot.feet
        self._foot_force = getattr(controller, "needs_foot_force", True)
        # foot -> normal force straight from the engine (Backend.foot_normal_forces), where it has it
        self._foot_forces = getattr(backend, "foot_normal_forces", None)
        if self.disturbances.pelvis_force is not None:
            backend.set_external_force(self.disturbances.pelvis_force)
        self.ticks = 0
        self.fell = False
        #: (time, pelvis height above the floor, tilt in degrees) of the fall, if it fell
        self.fall_state: tuple[float, float, float] | None = None
        #: every touchdown so far (the controller's step records, from its telemetry)
        self.steps: list = []
        self.last: Tick | None = None
        self._clock: WallClock | None = None
        self._wall: float | None = None

    @property
    def wall_s(self) -> float:
        """Wall time of :meth:`run` (so far, while it runs), s."""
        if self._wall is not None:
            return self._wall
        return self._clock.elapsed() if self._clock is not None else 0.0

    @property
    def sim_time(self) -> float:
        return float(self.backend.time)

    def tick(self) -> Tick:
        """One control tick: observe -> command -> control -> step the engine."""
        sim = self.backend
        state = sim.measured_state()
        contacts = foot_force = None
        if self._foot_force:
            if self.viewer is None and self._foot_forces is not None:  # (the viewer draws the contacts)
                foot_force = self._foot_forces(self.feet)
            else:
                contacts = sim.contacts()
                foot_force = {f: sum(contacts[c].normal_force for c in names) for f, names in self.feet.items()}
        command = self.command(state.t, sim.control_dt, state)
        bias = self.disturbances.velocity_bias
        t0 = time.perf_counter()
        if bias is None:
            out = self.controller.update(state.t, state.q, state.v, foot_force, command)
        else:
            out = self.controller.update(state.t, state.q, state.v, foot_force, command, velocity_bias=bias(state.t))
        t1 = time.perf_counter()
        sim.step(out.tau)
        tick = Tick(sim, state, command, foot_force, out, t1 - t0, time.perf_counter() - t1,
                    None if self.viewer is None else contacts)
        steps = getattr(out.telemetry, "steps", ())
        if steps:
            self.steps.extend(steps)
        self.ticks += 1
        self.last = tick
        return tick

    def fallen(self, tick: Tick) -> bool:
        """Judge ``tick`` by the fall criteria (and remember a fall)."""
        if self.fall is None:
            return False
        state = tick.measured if self.fall.measured else tick.state
        fallen = self.fall.check(state.q, self.backend.config.floor_height)
        if fallen is None:
            return False
        self.fell = True
        self.fall_state = (float(state.t), *fallen)
        log.warning("robot fell at t = %.3f s (pelvis %.3f m above the floor, tilt %.1f deg)", *self.fall_state)
        return True

    def run(self, duration: float, guard: RunGuard | None = None, note: str | None = None,
            progress: str | None = None) -> Episode:
        """Tick for ``duration`` s of simulated time (whole control ticks), or until a fall or
        ``command.done``; return self.

        ``guard``: told the loop runs (``note``: the line it prints), checked before every tick
        (a signal stops the run there), told of a fall. ``progress``: a progress bar's label
        (None: no bar).
        """
        from tqdm import tqdm

        n = int(round(duration / self.backend.control_dt))
        self._clock, self._wall = WallClock(), None
        try:
            if guard is not None:
                guard.running(note)
            for _ in tqdm(range(n), desc=progress, leave=False, mininterval=2.0, disable=None if progress else True):
                if guard is not None:
                    guard.check()  # SIGINT/SIGTERM: stop here, between whole ticks
                tick = self.tick()
                if self.record is not None:
                    self.record(self.recorder, tick)
                if self.viewer is not None:
                    self.draw(tick)
                if getattr(self.command, "done", False):  # e.g. the end of a path
                    break
                if self.fallen(tick):
                    if guard is not None:
                        guard.fell = True
                    break
        finally:
            self._wall = self._clock.elapsed()
        return self

    def draw(self, tick: Tick) -> None:
        """Draw ``tick`` in the viewer: the robot, its COM and contact forces, the pelvis force,
        and the markers of the controller's telemetry (for a walk the footholds, the step target,
        the swing reference and the prediction)."""
        tel = tick.telemetry
        q = tick.state.q
        markers: dict[str, Any] = tel.markers(self.steps)
        self.viewer.update(tick.t, q, com=tel.com, contact_forces=contact_arrows(tick.output, tick.contacts),
                           external_force=(q[:3], self.backend.applied_external_force), **markers)


def run_episode(robot, backend, controller, command, duration: float, disturbances: Disturbances | None = None,
                recorder: TimeSeries | None = None, *, record: Callable[[TimeSeries, Tick], None] | None = None,
                fall: FallCriteria | None = None, viewer=None, guard: RunGuard | None = None,
                note: str | None = None, progress: str | None = None) -> Episode:
    """Build an :class:`Episode` and :meth:`~Episode.run` it for ``duration`` s; return it
    (``ticks``, ``fell``, ``fall_state``, ``steps``, ``wall_s``, ``sim_time``, ``last``)."""
    episode = Episode(robot, backend, controller, command, disturbances, recorder, record=record, fall=fall,
                      viewer=viewer)
    return episode.run(duration, guard=guard, note=note, progress=progress)
