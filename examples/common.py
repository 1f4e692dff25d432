"""What every example shares: the command line, the run folder and its three output files.

Every script in ``examples/`` takes ``--robot``, ``--backend mujoco|pybullet``,
``--duration SECONDS``, ``--seed N``, ``--out DIR`` (default ``runs/<example>-<timestamp>``)
and ``--viz``; prints a one-screen summary; and writes ``DIR/summary.json``,
``DIR/timeseries.npz`` and ``DIR/plot.png``, also when the robot falls. ``summary.json``
always holds ``fell``, ``sim_time_s``, ``wall_time_s``, ``realtime_factor``, ``ticks`` and
``qp_failures`` plus what the example measures.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger("examples")

#: how a run ended (``summary.json["status"]``)
STATUSES = ("completed", "fell", "interrupted", "error")

BACKENDS = ("mujoco", "pybullet")
REQUIRED_KEYS = ("fell", "sim_time_s", "wall_time_s", "realtime_factor", "ticks", "qp_failures")


def finite_float(text: str) -> float:
    """argparse type: a finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0."""
    value = finite_float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0."""
    value = finite_float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def nonnegative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def parser(example: str, description: str, robots: tuple[str, ...] = ("cassie",),
           default_duration: float = 10.0) -> argparse.ArgumentParser:
    """The common command line of the examples (add the example's own options to it)."""
    p = argparse.ArgumentParser(prog=f"examples/{example}.py", description=description)
    p.set_defaults(example=example)
    p.add_argument("--robot", default=robots[0], choices=robots, help="robot to run (default %(default)s)")
    p.add_argument("--backend", default="mujoco", choices=BACKENDS, help="physics engine (default %(default)s)")
    p.add_argument("--duration", type=positive_float, default=default_duration, help="simulated seconds")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
    p.add_argument("--out", default=None, help="output folder (default runs/<example>-<timestamp>)")
    p.add_argument("--viz", nargs="?", const="new", default=None, metavar="ZMQ_URL",
                   help="live meshcat view: start a server (default) or connect to ZMQ_URL")
    return p


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    """``--plant-seed/--plant-factors/--plant-scale``: simulate a randomized plant (robots.draw_plant)."""
    g = p.add_argument_group("plant (what the simulator runs; the controller keeps the nominal model)")
    g.add_argument("--plant-seed", type=nonnegative_int, default=None,
                   help="simulate the randomized plant drawn from this seed (default: the nominal plant)")
    g.add_argument("--plant-factors", default="all",
                   help="factors of model error drawn, 'all' or comma-separated names (default %(default)s)")
    g.add_argument("--plant-scale", type=nonnegative_float, default=1.0,
                   help="scale of the randomization ranges (1: the moderate ranges)")
    g.add_argument("--plant", default=None, metavar="FILE",
                   help="simulate your own plant file of the robot (MJCF, MuJoCo; docs/user-plant.md)")
    g.add_argument("--plant-map", default=None, metavar="MAP", help="map TOML relating --plant to the robot model")


def plant_options(args: argparse.Namespace, p: argparse.ArgumentParser) -> dict:
    """``backends.make`` keyword arguments of ``--plant/--plant-map`` (checked here, before any work)."""
    if args.plant is None and args.plant_map is None:
        return {}
    if args.plant is None or args.plant_map is None:
        p.error("--plant and --plant-map go together (the plant file and its map TOML)")
    for opt, path in (("--plant", args.plant), ("--plant-map", args.plant_map)):
        if not os.path.isfile(path):
            p.error(f"{opt} {path!r}: no such file")
    if args.backend != "mujoco":
        p.error(f"--plant needs --backend mujoco (a user plant file in {args.backend} is not supported yet)")
    if getattr(args, "plant_seed", None) is not None:
        p.error("--plant and --plant-seed exclude each other (your plant file, or a randomized one)")
    return {"plant": args.plant, "plant_map": args.plant_map}


def plant_draw(args: argparse.Namespace, p: argparse.ArgumentParser, robot_desc=None):
    """The :class:`robots.PlantDraw` the plant options ask for (None: nominal); errors go to ``p.error``."""
    if getattr(args, "plant_seed", None) is None:
        return None
    import robots

    try:
        ranges = robots.RandomizationRanges().scaled(args.plant_scale)
        return robots.draw_plant(args.plant_seed, robot_desc, factors=args.plant_factors, ranges=ranges)
    except ValueError as err:
        p.error(str(err))


def run_dir(args: argparse.Namespace) -> str:
    """Create and return the output folder of this run.

    The default ``runs/<example>-<timestamp>`` gets a ``-2``, ``-3``... suffix when taken, so
    two runs started in the same second never share a folder.
    """
    if args.out:
        out = args.out
        if os.path.exists(out) and not os.path.isdir(out):
            raise SystemExit(f"error: --out {out!r} exists and is not a folder")
    else:
        base = os.path.join("runs", f"{args.example}-{time.strftime('%Y%m%d-%H%M%S')}")
        out, k = base, 1
        while True:
            try:
                os.makedirs(out)
                break
            except FileExistsError:
                k += 1
                out = f"{base}-{k}"
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        raise SystemExit(f"error: cannot create the output folder {out!r}: {err.strerror}") from None
    return out


class RunGuard:
    """Records how a run's main loop ended, so its results are written whatever stops it.

    ``with RunGuard() as guard: <loop>``: SIGTERM becomes a KeyboardInterrupt while inside
    (main thread only); a KeyboardInterrupt sets ``status = "interrupted"``, any other
    exception ``status = "error"`` with ``message`` (logged with its traceback); both are
    swallowed so the caller goes on to write its summary. Set ``guard.fell = True`` in the
    loop for a fall; otherwise the status is ``completed``.
    """

    def __init__(self) -> None:
        self.status = "completed"
        self.message: str | None = None
        self.fell = False
        self._old = None

    def __enter__(self) -> "RunGuard":
        if threading.current_thread() is threading.main_thread():
            def on_term(signum, frame):
                raise KeyboardInterrupt(f"signal {signum}")

            self._old = signal.signal(signal.SIGTERM, on_term)
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)
        if exc_type is None:
            self.status = "fell" if self.fell else "completed"
            return False
        if issubclass(exc_type, KeyboardInterrupt):
            self.status, self.message = "interrupted", str(exc) or "KeyboardInterrupt"
            log.warning("run interrupted (%s): writing the results so far", self.message)
            return True
        if issubclass(exc_type, Exception):
            self.status, self.message = "error", f"{exc_type.__name__}: {exc}"
            log.error("run stopped by an error: %s\n%s", self.message, "".join(traceback.format_tb(tb)[-3:]))
            return True
        return False

    def fields(self) -> dict:
        """``status`` (and ``message`` when there is one) for summary.json."""
        return {"status": self.status, **({"message": self.message} if self.message else {})}


@dataclass
class TimeSeries:
    """Per-tick (or per-step) records, saved as one NPZ of stacked arrays."""

    columns: dict[str, list] = field(default_factory=dict)

    def add(self, **values) -> None:
        for k, v in values.items():
            self.columns.setdefault(k, []).append(np.array(v, dtype=float))  # a copy: callers pass live buffers

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.columns.items() if v}

    def save(self, path: str) -> None:
        np.savez_compressed(path, **self.arrays())


def _jsonable(x):
    """JSON-ready copy of x; non-finite floats become None (standard JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path: str, data: dict) -> None:
    """Write ``data`` as standard JSON, atomically (a temporary file renamed into place)."""
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as fh:
        json.dump(_jsonable(data), fh, indent=2, allow_nan=False)
    os.replace(tmp, path)


def finish(out: str, summary: dict, series: TimeSeries, plot: Callable[[dict[str, np.ndarray], str], None]) -> dict:
    """Write timeseries.npz, plot.png and then summary.json (last, atomically: a folder with a
    summary.json is a finished run); print the summary; return it.

    A plot that fails is logged and recorded in ``summary["plot_error"]``; the data are kept.
    """
    missing = [k for k in REQUIRED_KEYS if k not in summary]
    if missing:
        raise ValueError(f"summary lacks the required keys {missing}")
    summary = _jsonable(summary)
    tmp = os.path.join(out, f"timeseries.tmp{os.getpid()}.npz")
    series.save(tmp)
    os.replace(tmp, os.path.join(out, "timeseries.npz"))
    import matplotlib

    matplotlib.use("Agg")
    try:
        plot(series.arrays(), os.path.join(out, "plot.png"))
    except Exception as err:  # a plot must never lose the run's data
        log.error("plot failed: %s", err)
        summary["plot_error"] = f"{type(err).__name__}: {err}"
    write_json(os.path.join(out, "summary.json"), summary)
    width = max(len(k) for k in summary)
    lines = [f"{k:<{width}}  {v}" for k, v in summary.items() if not isinstance(v, (list, dict)) or len(str(v)) < 120]
    print("\n".join(lines + [f"{'output':<{width}}  {out}"]))
    sys.stdout.flush()
    return summary


class WallClock:
    """Wall time of a run, for the real-time factor."""

    def __init__(self) -> None:
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def contact_arrows(cache, contacts) -> dict:
    """Touching contact point -> (world position (3,), world force (3,)), for the viewer.

    Args:
        cache: the controller's :class:`wbc.KinematicsCache` of the tick (frame positions).
        contacts: ``backend.contacts()``.
    """
    return {n: (cache.placement(cache.frame_id(n)).translation.copy(), c.force) for n, c in contacts.items() if c.active}
