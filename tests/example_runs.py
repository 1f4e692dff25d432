"""Running the example scripts from the tests: each as a child process, as a user runs it
(``python examples/<name>.py ...``); nothing imports examples/."""

from __future__ import annotations

import json
import os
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
