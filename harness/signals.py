"""How SIGINT and SIGTERM stop this process: one policy, in this module only.

* **From the first line.** :func:`restore_defaults` (called when :mod:`harness.cli` is
  imported, the first import of every example) gives SIGINT a KeyboardInterrupt handler and
  SIGTERM ``SIG_DFL`` whatever this process inherited: a shell without job control starts
  ``cmd &`` with SIGINT ignored, and Python then installs no KeyboardInterrupt handler at all,
  so a Ctrl-C (or a batch's SIGINT) would be dropped. The handler also records the signal:
  Python raises a signal's KeyboardInterrupt in whatever bytecode runs, and one raised in a
  weakref callback (importlib's module locks have them) is printed and dropped; the recorded
  signal is raised again when the run takes its signals (:func:`install`), so a Ctrl-C while
  the script starts is never lost.
* **A run takes them** once it has its folder (:func:`take`): from then on a signal only
  records itself (:func:`stop_requested`), and the run (:class:`harness.results.RunGuard`)
  stops at its next tick boundary, or at once while it loads or waits on children.
* **A stop is never lost.** A signal that lands after a run's loop (while its results are
  written, :func:`held`) is recorded too, and the run still ends ``interrupted`` (exit
  status 130); so does a batch stopped while its running children write their folders: any
  number of further signals while it waits for them are recorded, never raised
  (:func:`held`), so the batch reports what its children wrote.

Process state: the signal that asked this process to stop (a handler can only leave a flag).
Only the main thread may change handlers; elsewhere these functions do nothing.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import sys
import threading
from collections.abc import Callable, Iterator

log = logging.getLogger(__name__)

#: the signals that stop a run (Ctrl-C, and what ``kill``, ``timeout`` and batches send)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: exit status of a run stopped by a signal (128 + SIGINT, as a shell reports it)
INTERRUPTED_EXIT = 130

#: the signal asking the runs of this process to stop (None: none)
_STOP: list[int | None] = [None]
#: whether that stop has been announced on stderr already (one line per Ctrl-C, not two)
_ANNOUNCED: list[bool] = [False]
#: a SIGINT that came before any run took the signals (its KeyboardInterrupt may have been
#: dropped where Python cannot raise it; :func:`install` raises it again)
_EARLY: list[int | None] = [None]


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def signal_name(signum: int) -> str:
    """``SIGINT``, ``SIGTERM``... (``signal N`` for a number with no name)."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _early_interrupt(signum, frame) -> None:
    """SIGINT before a run has taken the signals: Python's KeyboardInterrupt, recorded first."""
    _EARLY[0] = signum
    raise KeyboardInterrupt


def _quiet_unraisable(previous):
    """``sys.unraisablehook``: a KeyboardInterrupt Python could not raise (it came in a weakref
    callback or a ``__del__``) is recorded by :func:`_early_interrupt` and raised again later:
    no 'Exception ignored' traceback for it; anything else goes to ``previous``."""

    def hook(unraisable) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and _EARLY[0] is not None:
            return
        previous(unraisable)

    return hook


def restore_defaults() -> None:
    """SIGINT: a KeyboardInterrupt (:func:`_early_interrupt`, Python's own behaviour plus a
    record); SIGTERM: the default (end the process), where the parent left them ignored, at
    the C default or at Python's default. A handler installed in this process (pytest's, Ray's
    in a Ray worker) is left as it is; so is Python's in an interactive session (a REPL, a
    notebook), where a KeyboardInterrupt caught by the user must not stop a later run."""
    if not _main_thread():
        return
    script = not sys.flags.interactive and hasattr(sys.modules.get("__main__"), "__file__")
    current = signal.getsignal(signal.SIGINT)
    if current in (signal.SIG_IGN, signal.SIG_DFL, None) or (script and current is signal.default_int_handler):
        signal.signal(signal.SIGINT, _early_interrupt if script else signal.default_int_handler)
        if script and sys.unraisablehook is sys.__unraisablehook__:
            sys.unraisablehook = _quiet_unraisable(sys.unraisablehook)
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_IGN, None):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)


def stop_requested() -> int | None:
    """The SIGINT/SIGTERM number that asked this process to stop, if one did."""
    return _STOP[0]


def request_stop(signum: int) -> None:
    """Record that ``signum`` asked this process to stop (the first one is kept)."""
    if _STOP[0] is None:
        _STOP[0] = signum


def announced() -> bool:
    """Whether the stop asked (:func:`stop_requested`) has had its line on stderr already."""
    return _ANNOUNCED[0]


def clear() -> None:
    """No stop asked (a new top-level run of this process)."""
    _STOP[0] = None
    _ANNOUNCED[0] = False


def announce(signum: int, what: str) -> None:
    """The line a stop signal gets on stderr (``SIGINT: <what>``); the run's own line when it
    stops is then left to the log file's level (one line per Ctrl-C, not two)."""
    log.warning("%s: %s", signal_name(signum), what)
    _ANNOUNCED[0] = True


def _record(signum, frame) -> None:
    first = _STOP[0] is None
    request_stop(signum)
    if first:
        announce(signum, "stopping the run as soon as it can write its results")


def install(handler: Callable) -> dict[int, object]:
    """Give every stop signal ``handler``; return the handlers it replaces (for :func:`restore`).

    Raises KeyboardInterrupt if a SIGINT came while the script started and its interrupt was
    dropped (:func:`_early_interrupt`): the process goes on only by mistake then."""
    if not _main_thread():
        return {}
    if _EARLY[0] is not None:
        raise KeyboardInterrupt(signal_name(_EARLY[0]))
    return {sig: signal.signal(sig, handler) for sig in STOP_SIGNALS}


def take() -> dict[int, object]:
    """A run has its folder: stop signals are recorded from now on (returns the old handlers)."""
    return install(_record)


def restore(old: dict[int, object]) -> None:
    """Put back handlers :func:`install` replaced."""
    for sig, handler in old.items():
        if handler is not None:
            signal.signal(sig, handler)


@contextlib.contextmanager
def held(note: str = "writing the results first") -> Iterator[None]:
    """While results are written, or a stopping batch waits for its children: any number of
    SIGINT/SIGTERM are recorded (:func:`stop_requested`) but cut nothing short."""
    if not _main_thread():
        yield
        return

    def hold(signum, frame):
        request_stop(signum)
        announce(signum, note)

    old = install(hold)
    try:
        yield
    finally:
        restore(old)


def current() -> dict[int, object]:
    """The handlers of the stop signals now (to restore after a library replaces them)."""
    if not _main_thread():
        return {}
    return {sig: signal.getsignal(sig) for sig in STOP_SIGNALS}
