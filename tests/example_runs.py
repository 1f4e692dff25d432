"""Running the example scripts from the tests: each as a child process, as a user runs it
(``python examples/<name>.py ...``); nothing imports examples/.

Refusals of bad input are also checked in this process (:func:`refusal`): the script's
``main`` loaded with :func:`runpy.run_path` (not imported) and called on the arguments, its
stderr and warnings captured; a few child processes per test keep the whole contract (one
line on the real stderr, exit status 2, no traceback)."""

from __future__ import annotations

import atexit
import contextlib
import io
import json
import logging
import os
import runpy
import subprocess
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = os.path.join(REPO, "examples")


def script_path(name: str) -> str:
    return os.path.join(EXAMPLES, f"{name}.py")


def run_script(name: str, *args: str, timeout: float = 1200, **kwargs) -> subprocess.CompletedProcess:
    """``python examples/<name>.py args``, its output captured (text)."""
    return subprocess.run([sys.executable, script_path(name), *args], capture_output=True, text=True,
                          timeout=timeout, **kwargs)


def run_example(name: str, out, *args: str, timeout: float = 1200) -> dict:
    """Run the example into ``out``; its summary.json (the folder must hold all three files and
    the exit status must match its status)."""
    res = run_script(name, *args, "--out", str(out), timeout=timeout)
    path = os.path.join(str(out), "summary.json")
    assert os.path.isfile(path), f"{name} {args}: exit {res.returncode}, no summary.json\n{res.stderr[-3000:]}"
    for f in ("timeseries.npz", "plot.png"):
        assert os.path.isfile(os.path.join(str(out), f)), f
    with open(path) as fh:
        summary = json.load(fh)
    expected = {"error": 1, "interrupted": 130}.get(summary.get("status"), 0)
    assert res.returncode == expected, (res.returncode, summary.get("status"), res.stderr[-3000:])
    return summary


def load_series(out) -> dict[str, np.ndarray]:
    with np.load(os.path.join(str(out), "timeseries.npz")) as z:
        return {k: z[k] for k in z.files}


_MAINS: dict[str, object] = {}


def example_main(name: str):
    """``main`` of examples/<name>.py, the script run by :func:`runpy.run_path` under another
    name than ``__main__`` (so it defines its functions and runs nothing; loaded once)."""
    if name not in _MAINS:
        _MAINS[name] = runpy.run_path(script_path(name), run_name=f"stepwise_example_{name}")["main"]
    return _MAINS[name]


def refusal(name: str, *args: str) -> tuple[object, str]:
    """``main(args)`` of examples/<name>.py in this process: ``(exit code, stderr)`` of the
    SystemExit it raises, with what it wrote on stderr and what it logged at WARNING and above
    (a child process would print those on its stderr). An exception other than SystemExit is
    the child's traceback: ``("exception", its traceback)``; a main that returns is not a
    refusal: ``(None, stderr)``."""
    import traceback
    import warnings

    err = io.StringIO()
    root = logging.getLogger()
    # the logging set-up of this process, restored after the call: a script's setup_logging
    # (harness.cli) adds its rate limit to every handler, which would then hold back the
    # records of later tests (caplog)
    saved = (root.level, list(root.handlers), {h: list(h.filters) for h in root.handlers})
    handler = logging.StreamHandler(err)
    handler.setLevel(logging.WARNING)
    root.addHandler(handler)
    code: object = None
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()), \
                warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")
            try:
                example_main(name)(list(args))
            except SystemExit as exc:
                code = exc.code
            except Exception:  # noqa: BLE001 - what would be a traceback in a child
                code = "exception"
                err.write(traceback.format_exc())
    finally:
        level, handlers, filters = saved
        for h in root.handlers:
            for f in h.filters:
                if f not in filters.get(h, []) and callable(getattr(f, "flush", None)):
                    atexit.unregister(f.flush)  # (its count of held-back records, logged at exit)
        for h, fs in filters.items():
            h.filters[:] = fs
        root.handlers[:] = handlers
        root.setLevel(level)
    for w in caught:  # (Python shows these on a child's stderr; deprecations only in __main__)
        if not issubclass(w.category, (DeprecationWarning, PendingDeprecationWarning)):
            err.write(f"{w.category.__name__}: {w.message}\n")
    return code, err.getvalue()


def run_in_process(name: str, *args: str) -> subprocess.CompletedProcess:
    """:func:`refusal` in the shape of :func:`run_script`'s answer (``returncode``, ``stderr``),
    for the tests that check refusals the same way in a child and in this process."""
    code, err = refusal(name, *args)
    return subprocess.CompletedProcess([name, *args], code, "", err)
