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
import contextlib
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

try:
    import fcntl
except ImportError:  # not POSIX: no folder locks (default folders stay unique by mkdir)
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger("examples")

# the repository's packages (robots, wbc, planners, backends, viz) next to this folder, so the
# examples run from a clone without an install too
_REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _REPO not in sys.path:
    sys.path.insert(1, _REPO)

#: how a run ended (``summary.json["status"]``)
STATUSES = ("completed", "fell", "interrupted", "error")

BACKENDS = ("mujoco", "pybullet")
#: ``planners.CONTROLLER_NAMES``, spelled out so that ``--help`` needs no import of planners
#: (scipy); tests/test_faults.py checks that the two agree.
CONTROLLERS = ("hlip", "adaptive-state", "adaptive-output")
REQUIRED_KEYS = ("fell", "sim_time_s", "wall_time_s", "realtime_factor", "ticks", "qp_failures")
#: the files of a result folder (a folder holding any of them holds results)
RESULT_FILES = ("summary.json", "timeseries.npz", "plot.png")
#: exit status of a refused command line (argparse's)
USAGE_ERROR = 2


def refuse(message: str) -> None:
    """Print ``error: <message>`` as one line on stderr and exit with status 2."""
    sys.stderr.write(f"error: {message}\n")
    sys.stderr.flush()
    raise SystemExit(USAGE_ERROR)


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: error: <message> (--help: usage)``, exit status 2."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (--help: usage)\n")
        sys.stderr.flush()
        raise SystemExit(USAGE_ERROR)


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


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    value = nonnegative_int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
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


def robot_choice(robots: tuple[str, ...], spec_files: bool):
    """argparse type of ``--robot``: one of ``robots``, or (``spec_files``) a robot spec ``*.toml`` file."""
    def parse(text: str) -> str:
        if text in robots:
            return text
        if spec_files and text.lower().endswith(".toml"):
            if not os.path.isfile(text):
                raise argparse.ArgumentTypeError(f"robot spec file {text!r} not found")
            return text
        more = " or a robot spec .toml file" if spec_files else ""
        raise argparse.ArgumentTypeError(f"invalid choice: {text!r} (choose from {', '.join(robots)}{more})")

    return parse


def parser(example: str, description: str, robots: tuple[str, ...] = ("cassie",),
           default_duration: float = 10.0, spec_files: bool = False) -> argparse.ArgumentParser:
    """The common command line of the examples (add the example's own options to it).

    ``spec_files``: ``--robot`` also takes the path of a robot spec TOML file (robots.spec).
    """
    p = ArgumentParser(prog=f"examples/{example}.py", description=description)
    p.set_defaults(example=example)
    metavar = "{" + ",".join(robots) + (",SPEC.toml}" if spec_files else "}")
    p.add_argument("--robot", default=robots[0], type=robot_choice(robots, spec_files), metavar=metavar,
                   help="robot to run (default %(default)s)")
    p.add_argument("--backend", default="mujoco", choices=BACKENDS, help="physics engine (default %(default)s)")
    p.add_argument("--duration", type=positive_float, default=default_duration, help="simulated seconds")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="random seed")
    p.add_argument("--out", default=None, help="output folder (default runs/<example>-<timestamp>); "
                                                "a folder holding results is refused without --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace the results already in --out")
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
        if robot_desc is None:  # the draw is for the robot the run simulates
            robot_desc = robots.nominal_description(args.robot)
        ranges = robots.RandomizationRanges().scaled(args.plant_scale)
        return robots.draw_plant(args.plant_seed, robot_desc, factors=args.plant_factors, ranges=ranges)
    except ValueError as err:
        p.error(str(err))


#: open lock files of the result folders this process writes (released by :func:`finish`)
_FOLDER_LOCKS: dict[str, int] = {}
#: signal handlers to restore when a folder is released (a run's folder is taken before its
#: RunGuard starts: a signal in between is recorded, and the guard's first check stops the run)
_FOLDER_SIGNALS: dict[str, dict] = {}


def _record_signal(signum, frame) -> None:
    _STOP[0] = signum
    log.warning("%s: stopping the run as soon as it can write its results", _signal_name(signum))


def _lock_folder(out: str) -> bool:
    """Hold ``out/.lock`` (an exclusive flock, released at exit or by :func:`release_folder`)."""
    if fcntl is None or os.path.abspath(out) in _FOLDER_LOCKS:
        return True
    fd = os.open(os.path.join(out, ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return False
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    key = os.path.abspath(out)
    _FOLDER_LOCKS[key] = fd
    if threading.current_thread() is threading.main_thread():
        if _GUARD_DEPTH[0] == 0:
            _STOP[0] = None  # a new top-level run: no stop asked yet
        _FOLDER_SIGNALS[key] = {sig: signal.signal(sig, _record_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    return True


def release_folder(out: str) -> None:
    """Let other runs write ``out`` again (after this run's results are written)."""
    key = os.path.abspath(out)
    fd = _FOLDER_LOCKS.pop(key, None)
    if fd is not None:
        os.close(fd)
    for sig, handler in _FOLDER_SIGNALS.pop(key, {}).items():
        signal.signal(sig, handler)


def run_dir(args: argparse.Namespace, resume: Callable[[str], bool] | None = None) -> str:
    """Create (or take) and return the output folder of this run, locked for this process.

    The default ``runs/<example>-<timestamp>`` gets a ``-2``, ``-3``... suffix when taken (the
    folder is made with an exclusive mkdir, so runs started in the same millisecond, from any
    number of processes, get distinct folders). An ``--out`` holding results (``RESULT_FILES``)
    is refused unless ``--overwrite`` (which deletes them first, so no two runs' files mix) or
    ``resume(out)`` is true (a sweep continuing its own folder); so is an ``--out`` another run
    is writing now. Refusals are one line and exit status 2.
    """
    if args.out:
        out = args.out
        if os.path.exists(out) and not os.path.isdir(out):
            refuse(f"--out {out!r} exists and is not a folder")
        existed = os.path.isdir(out)
        try:
            os.makedirs(out, exist_ok=True)
            if not os.access(out, os.W_OK | os.X_OK):
                raise PermissionError(13, "Permission denied")
            locked = _lock_folder(out)
        except OSError as err:
            refuse(f"--out {out!r}: cannot create or write the folder ({err.strerror or err})")
        if not locked:
            refuse(f"--out {out!r} is being written by another run now; choose another folder")
        held = [f for f in RESULT_FILES if os.path.exists(os.path.join(out, f))]
        if held and not (resume is not None and resume(out)):
            if not getattr(args, "overwrite", False):
                release_folder(out)
                refuse(f"--out {out!r} already holds results ({', '.join(held)}); "
                       "choose another folder or add --overwrite")
            for f in held:
                os.remove(os.path.join(out, f))
        if not existed:
            log.debug("created %s", out)
        return out
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = os.path.join("runs", f"{args.example}-{stamp}")
    out, k = base, 1
    while True:
        try:
            os.makedirs(out)
            break
        except FileExistsError:
            k += 1
            out = f"{base}-{k}"
        except OSError as err:
            refuse(f"cannot create the output folder {out!r} ({err.strerror or err}); give --out DIR")
    if not _lock_folder(out):  # pragma: no cover - a folder this process just made
        refuse(f"cannot lock the new output folder {out!r}")
    return out


#: signal asking the runs of this process to stop (None: none); see :class:`RunGuard`
_STOP: list[int | None] = [None]
_GUARD_DEPTH = [0]


def stop_requested() -> int | None:
    """The SIGINT/SIGTERM number that asked this process to stop, if one did (batches check it
    between runs)."""
    return _STOP[0]


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


class RunGuard:
    """Records how a run ended, so its results are written whatever stops it.

    ``with RunGuard() as guard:`` around the setup and the main loop of a run:

    * SIGINT and SIGTERM are caught inside (main thread only). Before :meth:`running` (model
      loading, which can take long) they stop the run at once as a KeyboardInterrupt; after it
      they only set a flag, and the loop's next :meth:`check` (call it at the top of every
      tick) stops the run at a tick boundary, so the time series hold whole ticks. Call
      :meth:`check` first thing inside too: a signal that came after :func:`run_dir` took the
      folder and before the guard was entered is recorded, and stops the run there.
    * A KeyboardInterrupt sets ``status = "interrupted"``, any other exception ``status =
      "error"`` with ``message`` (logged with the end of its traceback); both are swallowed,
      so the caller goes on to write its results. ``started`` tells whether the setup was
      complete (False: write them with :func:`finish_early`).
    * Set ``guard.fell = True`` in the loop for a fall; otherwise the status is ``completed``.
    """

    def __init__(self) -> None:
        self.status = "completed"
        self.message: str | None = None
        self.fell = False
        self.started = False
        self.deferred = False
        self._old: dict[int, object] = {}

    def _on_signal(self, signum, frame) -> None:
        _STOP[0] = signum
        if not self.deferred:
            raise KeyboardInterrupt(_signal_name(signum))
        log.warning("%s: stopping at the end of this tick", _signal_name(signum))

    def __enter__(self) -> "RunGuard":
        _GUARD_DEPTH[0] += 1
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._on_signal)
        return self

    def running(self, note: str | None = None, defer: bool = True) -> None:
        """The setup is done; from now on a signal stops the run at the next :meth:`check`
        (``defer=False``: at once, for loops that wait on other processes). ``note``: a line
        printed now (what runs, where its results go)."""
        self.started = True
        self.deferred = defer
        if note:
            print(note, flush=True)
        self.check()

    def check(self) -> None:
        """Raise KeyboardInterrupt if a signal asked the run to stop."""
        if _STOP[0] is not None:
            raise KeyboardInterrupt(_signal_name(_STOP[0]))

    def __exit__(self, exc_type, exc, tb) -> bool:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
        _GUARD_DEPTH[0] -= 1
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


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """While results are written, SIGINT/SIGTERM are recorded (for a batch to stop after this
    run) but do not cut the writing short."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def hold(signum, frame):
        _STOP[0] = signum
        log.warning("%s: writing the results first", _signal_name(signum))

    old = {sig: signal.signal(sig, hold) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def exit_status(summary: dict) -> int:
    """Process exit status of a finished run: 0 completed or fell, 1 error, 130 interrupted."""
    return {"error": 1, "interrupted": 130}.get(summary.get("status", "completed"), 0)


@dataclass
class TimeSeries:
    """Per-tick (or per-step) records, saved as one NPZ of stacked arrays."""

    columns: dict[str, list] = field(default_factory=dict)

    def add(self, **values) -> None:
        rows = {k: np.array(v, dtype=float) for k, v in values.items()}  # copies: callers pass live buffers
        for k, v in rows.items():
            self.columns.setdefault(k, []).append(v)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.stack(v) for k, v in self.columns.items() if v}

    def save(self, path: str) -> None:
        """Write the NPZ atomically (a temporary file renamed to ``path``)."""
        tmp = _temporary(path)
        try:
            np.savez_compressed(tmp, **self.arrays())
            os.replace(tmp, path)
        finally:
            _discard(tmp)


def _temporary(path: str) -> str:
    """A temporary name next to ``path``, unique to this process and thread, same extension."""
    root, ext = os.path.splitext(path)
    return f"{root}.tmp{os.getpid()}-{threading.get_ident()}{ext}"


def _discard(path: str) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.remove(path)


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
    tmp = _temporary(path)
    try:
        with open(tmp, "w") as fh:
            json.dump(_jsonable(data), fh, indent=2, allow_nan=False)
        os.replace(tmp, path)
    finally:
        _discard(tmp)


def _placeholder_plot(path: str, text: str) -> None:
    """A plot.png saying why there is no plot (a result folder always has its three files)."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(6, 2))
    fig.text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def _rounded(value):
    """``value`` for printing: floats to 4 significant digits, inside lists and dicts too (the
    JSON keeps full precision)."""
    if isinstance(value, float):
        return float(f"{value:.4g}")
    if isinstance(value, (list, tuple)):
        return [_rounded(v) for v in value]
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def finish(out: str, summary: dict, series: TimeSeries, plot: Callable[[dict[str, np.ndarray], str], None]) -> dict:
    """Write timeseries.npz, plot.png and then summary.json, each atomically (a temporary file
    renamed into place), summary.json last: a folder with a summary.json is a finished run.
    Print the summary; release the folder (:func:`run_dir`); return the summary.

    A plot that fails is logged and recorded in ``summary["plot_error"]`` and plot.png says
    so; the data are kept. SIGINT/SIGTERM while writing do not cut it short.
    """
    missing = [k for k in REQUIRED_KEYS if k not in summary]
    if missing:
        raise ValueError(f"summary lacks the required keys {missing}")
    summary = _jsonable(summary)
    summary.setdefault("status", "fell" if summary["fell"] else "completed")
    png = os.path.join(out, "plot.png")
    with _signals_held():
        series.save(os.path.join(out, "timeseries.npz"))
        import matplotlib

        matplotlib.use("Agg")
        tmp = _temporary(png)
        try:
            plot(series.arrays(), tmp)
            os.replace(tmp, png)
        except Exception as err:  # a plot must never lose the run's data
            log.error("plot failed: %s", err)
            summary["plot_error"] = f"{type(err).__name__}: {err}"
            try:
                _placeholder_plot(tmp, f"no plot ({summary['status']}):\n{summary['plot_error'][:200]}")
                os.replace(tmp, png)
            except Exception as err2:  # noqa: BLE001
                log.error("placeholder plot failed too: %s", err2)
        finally:
            _discard(tmp)
        write_json(os.path.join(out, "summary.json"), summary)
    release_folder(out)
    width = max(len(k) for k in summary)
    shown = {k: _rounded(v) for k, v in summary.items()}
    lines = [f"{k:<{width}}  {v}" for k, v in shown.items() if not isinstance(v, (list, dict)) or len(str(v)) < 120]
    print("\n".join(lines + [f"{'output':<{width}}  {out}"]))
    sys.stdout.flush()
    return summary


def finish_early(out: str, head: dict, guard: RunGuard, wall_s: float,
                 plot: Callable[[dict[str, np.ndarray], str], None] | None = None) -> dict:
    """Results of a run stopped before its first tick (while loading the models): summary.json
    with ``head`` (what the command line asked for), the guard's status and zero counts, an
    empty timeseries.npz and a plot.png saying why."""
    summary = {**head, "fell": False, **guard.fields(), "sim_time_s": 0.0, "wall_time_s": wall_s,
               "realtime_factor": 0.0, "ticks": 0, "qp_failures": 0}

    def no_plot(series, path):
        raise RuntimeError(f"the run stopped before its first tick ({guard.message})")

    return finish(out, summary, TimeSeries(), no_plot if plot is None else plot)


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
