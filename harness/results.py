"""A run's result folder: claiming it, its lock, the signals that stop a run, atomic files,
the status of how the run ended and the one-screen summary.

A folder with a ``summary.json`` is a finished run: ``timeseries.npz`` and ``plot.png`` are
written first, each to a temporary name renamed into place, ``summary.json`` last.
``summary.json`` always holds ``status``, ``fell``, ``sim_time_s``, ``wall_time_s``,
``realtime_factor``, ``ticks`` and ``qp_failures`` plus what the run measures.

How signals stop a run is :mod:`harness.signals` (one policy); a run takes them with its
folder (:func:`run_dir`) and gives them back with it (:func:`release_folder`).

Process state: the open folder locks; nothing else is global.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import threading
import time
import traceback
import zipfile
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from . import signals
from .cli import refuse
from .engine_log import route_engine_warnings  # noqa: F401  (part of this module's API)
from .plots import NoPlot  # noqa: F401  (part of this module's API)
from .files import discard, jsonable, temporary_path, write_json, write_npz  # noqa: F401  (part of this module's API)

try:
    import fcntl
except ImportError:  # not POSIX: no folder locks (default folders stay unique by mkdir)
    fcntl = None  # type: ignore[assignment]

if TYPE_CHECKING:
    import argparse

    from .recorder import TimeSeries

log = logging.getLogger(__name__)

#: how a run ended (``summary.json["status"]``)
STATUSES = ("completed", "fell", "interrupted", "error")
REQUIRED_KEYS = ("fell", "sim_time_s", "wall_time_s", "realtime_factor", "ticks", "qp_failures")
#: the files of a result folder (a folder holding any of them holds results)
RESULT_FILES = ("summary.json", "timeseries.npz", "plot.png")
#: statuses after which a run is not repeated when a batch resumes
FINAL_STATUSES = ("completed", "fell")

#: open lock files of the result folders this process writes (released by :func:`finish`)
_FOLDER_LOCKS: dict[str, int] = {}
#: signal handlers to restore when a folder is released (a run's folder is taken before its
#: RunGuard starts: a signal in between is recorded, and the guard's first check stops the run)
_FOLDER_SIGNALS: dict[str, dict] = {}
_GUARD_DEPTH = [0]
#: the files a run of ours writes into its folder besides RESULT_FILES (its lock, a batch's log)
RUN_OWN_FILES = (".lock", "log.txt")

stop_requested = signals.stop_requested  # (part of this module's API: batches check it between runs)
_signal_name = signals.signal_name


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
            signals.clear()  # a new top-level run: no stop asked yet
        _FOLDER_SIGNALS[key] = signals.take()
    return True


def folder_in_use(out: str) -> bool:
    """Whether another process holds ``out/.lock`` now (writes that run folder)."""
    path = os.path.join(out, ".lock")
    if fcntl is None or not os.path.isfile(path) or os.path.abspath(out) in _FOLDER_LOCKS:
        return False
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    finally:
        os.close(fd)  # (closing releases the lock taken just now)
    return False


def release_folder(out: str) -> None:
    """Let other runs write ``out`` again (after this run's results are written)."""
    key = os.path.abspath(out)
    fd = _FOLDER_LOCKS.pop(key, None)
    if fd is not None:
        os.close(fd)
    signals.restore(_FOLDER_SIGNALS.pop(key, {}))


#: the manifest of a batch folder (harness.batch): a folder holding one is a batch's, never a run's
BATCH_MANIFEST = "batch.json"


def run_is_ours(out: str, had_lock: bool | None = None) -> bool:
    """Whether the results in ``out`` were written by a run of ours: it holds the ``.lock``
    every run takes first (``had_lock``: whether it did before this process took it), or a
    ``summary.json`` that is one of ours (a JSON object with a known ``status``)."""
    if had_lock if had_lock is not None else os.path.isfile(os.path.join(out, ".lock")):
        return True
    summary = read_summary(out)
    return summary is not None and summary.get("status") in STATUSES


def run_dir(args: argparse.Namespace, batch: bool = False) -> str:
    """Create (or take) and return the output folder of this run, locked for this process.

    ``args``: ``out`` (None: the default folder), ``example`` (its name) and ``overwrite``.
    The default ``runs/<example>-<timestamp>`` gets a ``-2``, ``-3``... suffix when taken (the
    folder is made with an exclusive mkdir, so runs started in the same millisecond, from any
    number of processes, get distinct folders). An ``--out`` another run is writing now is
    refused, and so is one holding a batch's manifest (``batch.json``: a run never shares a
    batch's folder). An ``--out`` holding results (``RESULT_FILES``) is refused unless
    ``--overwrite``, which removes those three files only, and only where a run of ours wrote
    them (:func:`run_is_ours`; else refused too). ``batch``: the caller
    (:func:`harness.batch.open_batch`) checks the folder's contents itself. Refusals are one
    line and exit status 2, before anything is removed.
    """
    if args.out is not None and not args.out.strip():
        refuse(f"--out {args.out!r}: an empty folder name (leave --out out for the default folder)")
    if args.out:
        out = args.out
        if os.path.exists(out) and not os.path.isdir(out):
            refuse(f"--out {out!r} exists and is not a folder")
        existed = os.path.isdir(out)
        had_lock = os.path.isfile(os.path.join(out, ".lock"))
        try:
            os.makedirs(out, exist_ok=True)
            if not os.access(out, os.W_OK | os.X_OK):
                raise PermissionError(13, "Permission denied")
            locked = _lock_folder(out)
        except OSError as err:
            refuse(f"--out {out!r}: cannot create or write the folder ({err.strerror or err})")
        if not locked:
            refuse(f"--out {out!r} is being written by another run now; choose another folder")
        if batch:
            return out
        if os.path.exists(os.path.join(out, BATCH_MANIFEST)):
            release_folder(out)
            refuse(f"--out {out!r} is a batch folder ({BATCH_MANIFEST}): a {args.example} result never shares a "
                   "batch's folder, with or without --overwrite; choose another folder")
        held = [f for f in RESULT_FILES if os.path.exists(os.path.join(out, f))]
        if held:
            if not getattr(args, "overwrite", False):
                release_folder(out)
                refuse(f"--out {out!r} already holds results ({', '.join(held)}); "
                       "choose another folder or add --overwrite")
            if not run_is_ours(out, had_lock):
                release_folder(out)
                refuse(f"--out {out!r} holds {', '.join(held)} that no run of ours wrote (no .lock, no summary.json "
                       "of ours): --overwrite removes only a run's own files; choose another folder")
            dirs = [f for f in held if os.path.isdir(os.path.join(out, f)) and not os.path.islink(os.path.join(out, f))]
            if dirs:
                release_folder(out)
                refuse(f"--out {out!r}: its {dirs[0]} is a folder, not a result file of ours; choose another folder")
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
        signals.request_stop(signum)
        if not self.deferred:
            raise KeyboardInterrupt(_signal_name(signum))
        signals.announce(signum, "stopping at the end of this tick")

    def __enter__(self) -> RunGuard:
        _GUARD_DEPTH[0] += 1
        self._old = signals.install(self._on_signal)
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
        if signals.stop_requested() is not None:
            raise KeyboardInterrupt(_signal_name(signals.stop_requested()))

    def __exit__(self, exc_type, exc, tb) -> bool:
        signals.restore(self._old)
        self._old = {}
        _GUARD_DEPTH[0] -= 1
        signum = signals.stop_requested()
        if exc_type is None and signum is not None and self.started:
            # a stop that landed after the loop's last check: the run still ends interrupted
            self.status, self.message = "interrupted", _signal_name(signum)
            log.log(logging.INFO if signals.announced() else logging.WARNING,
                    "run interrupted (%s) as it ended: writing its results", self.message)
            return False
        if exc_type is None:
            self.status = "fell" if self.fell else "completed"
            return False
        if issubclass(exc_type, KeyboardInterrupt):
            self.status = "interrupted"
            self.message = str(exc) or (_signal_name(signum) if signum is not None else "KeyboardInterrupt")
            # one line per stop: the signal's own line, if it had one, said it already
            log.log(logging.INFO if signals.announced() else logging.WARNING,
                    "run interrupted (%s): writing the results so far", self.message)
            return True
        if issubclass(exc_type, Exception):
            self.status, self.message = "error", f"{exc_type.__name__}: {exc}"
            log.error("run stopped by an error: %s\n%s", self.message, "".join(traceback.format_tb(tb)[-3:]))
            return True
        return False

    def fields(self) -> dict:
        """``status`` (and ``message`` when there is one) for summary.json."""
        return {"status": self.status, **({"message": self.message} if self.message else {})}


def exit_status(summary: dict) -> int:
    """Process exit status of a finished run: 0 completed or fell, 1 error, 130 interrupted
    (also for a stop that came after its results were written)."""
    status = summary.get("status", "completed")
    if signals.stop_requested() is not None and status != "error":
        return signals.INTERRUPTED_EXIT
    return {"error": 1, "interrupted": signals.INTERRUPTED_EXIT}.get(status, 0)


def read_summary(out: str) -> dict | None:
    """The ``summary.json`` of the run folder ``out`` (None: none, not readable, or no JSON object)."""
    try:
        with open(os.path.join(out, "summary.json")) as fh:
            summary = json.load(fh)
    except (OSError, ValueError, RecursionError):
        return None
    return summary if isinstance(summary, dict) else None


def check_finished(out: str) -> tuple[dict | None, str]:
    """Whether ``out`` holds a whole finished run: (its summary, "") or (None, why not).

    Finished: ``summary.json`` a JSON object with every :data:`REQUIRED_KEYS` and a status
    in :data:`FINAL_STATUSES`; ``timeseries.npz`` a whole zip (each member's checksum read,
    nothing loaded); a non-empty ``plot.png``. A folder without ``summary.json`` is not
    finished (why: "not run").
    """
    path = os.path.join(out, "summary.json")
    if not os.path.exists(path):
        return None, "not run"
    summary = read_summary(out)
    if summary is None:
        return None, "summary.json is no JSON object"
    status = summary.get("status", "completed" if "fell" in summary else None)
    if status not in FINAL_STATUSES:
        return None, f"status {status}"
    missing = [k for k in REQUIRED_KEYS if k not in summary]
    if missing:
        return None, f"summary.json lacks {', '.join(missing)}"
    npz = os.path.join(out, "timeseries.npz")
    try:
        with zipfile.ZipFile(npz) as z:
            bad = z.testzip()
        if bad is not None:
            return None, f"timeseries.npz: {bad} is damaged"
    except (OSError, zipfile.BadZipFile, EOFError, ValueError, RuntimeError) as err:  # (zlib errors too)
        return None, f"timeseries.npz unreadable ({type(err).__name__})"
    except Exception as err:  # noqa: BLE001 - zlib.error and the like: a damaged file
        return None, f"timeseries.npz unreadable ({type(err).__name__})"
    try:
        if os.path.getsize(os.path.join(out, "plot.png")) == 0:
            return None, "plot.png is empty"
    except OSError:
        return None, "no plot.png"
    return summary, ""


def finished_summary(out: str) -> dict | None:
    """The summary of a whole finished run in ``out`` (:func:`check_finished`), else None."""
    return check_finished(out)[0]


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
    Print the summary (one screen); release the folder (:func:`run_dir`); return the summary.

    ``plot(arrays, path)`` draws the figure of the series' arrays into ``path``. A plot that
    fails is logged and recorded in ``summary["plot_error"]`` and plot.png says so; the data
    are kept. SIGINT/SIGTERM while writing do not cut it short.
    """
    missing = [k for k in REQUIRED_KEYS if k not in summary]
    if missing:
        raise ValueError(f"summary lacks the required keys {missing}")
    summary = jsonable(summary)
    summary.setdefault("status", "fell" if summary["fell"] else "completed")
    png = os.path.join(out, "plot.png")
    with signals.held():
        arrays = series.arrays()
        write_npz(os.path.join(out, "timeseries.npz"), arrays)
        import matplotlib

        matplotlib.use("Agg")
        tmp = temporary_path(png)
        try:
            plot(arrays, tmp)
            os.replace(tmp, png)
        except Exception as err:  # a plot must never lose the run's data
            if isinstance(err, NoPlot):  # (intended: the placeholder says why, no error to report)
                log.info("no plot: %s", err)
            else:
                log.error("plot failed: %s", err)
            summary["plot_error"] = f"{type(err).__name__}: {err}"
            try:
                _placeholder_plot(tmp, f"no plot ({summary['status']}):\n{summary['plot_error'][:200]}")
                os.replace(tmp, png)
            except Exception as err2:  # noqa: BLE001
                log.error("placeholder plot failed too: %s", err2)
        finally:
            discard(tmp)
        signum = signals.stop_requested()
        if signum is not None and summary["status"] in FINAL_STATUSES:  # a stop after the loop: still a stop
            summary["status"], summary["message"] = "interrupted", f"{_signal_name(signum)} as the run ended"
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
    from .recorder import TimeSeries

    summary = {**head, "fell": False, **guard.fields(), "sim_time_s": 0.0, "wall_time_s": wall_s,
               "realtime_factor": 0.0, "ticks": 0, "qp_failures": 0}

    def no_plot(series, path):
        raise NoPlot(f"the run stopped before its first tick ({guard.message})")

    return finish(out, summary, TimeSeries(), no_plot if plot is None else plot)


class WallClock:
    """Wall time of a run, for the real-time factor."""

    def __init__(self) -> None:
        self.start = time.perf_counter()

    def restart(self) -> None:
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def close_all(*closables) -> None:
    """``close()`` each of ``closables`` that is not None (engines, viewers)."""
    for c in closables:
        if c is not None:
            c.close()
