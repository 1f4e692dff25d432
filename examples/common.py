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
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

BACKENDS = ("mujoco", "pybullet")
REQUIRED_KEYS = ("fell", "sim_time_s", "wall_time_s", "realtime_factor", "ticks", "qp_failures")


def positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def parser(example: str, description: str, robots: tuple[str, ...] = ("cassie",),
           default_duration: float = 10.0) -> argparse.ArgumentParser:
    """The common command line of the examples (add the example's own options to it)."""
    p = argparse.ArgumentParser(prog=f"examples/{example}.py", description=description)
    p.set_defaults(example=example)
    p.add_argument("--robot", default=robots[0], choices=robots, help="robot to run (default %(default)s)")
    p.add_argument("--backend", default="mujoco", choices=BACKENDS, help="physics engine (default %(default)s)")
    p.add_argument("--duration", type=positive_float, default=default_duration, help="simulated seconds")
    p.add_argument("--seed", type=int, default=0, help="random seed")
    p.add_argument("--out", default=None, help="output folder (default runs/<example>-<timestamp>)")
    p.add_argument("--viz", nargs="?", const="new", default=None, metavar="ZMQ_URL",
                   help="live meshcat view: start a server (default) or connect to ZMQ_URL")
    return p


def run_dir(args: argparse.Namespace) -> str:
    """Create and return the output folder of this run."""
    out = args.out or os.path.join("runs", f"{args.example}-{time.strftime('%Y%m%d-%H%M%S')}")
    os.makedirs(out, exist_ok=True)
    return out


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
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


def finish(out: str, summary: dict, series: TimeSeries, plot: Callable[[dict[str, np.ndarray], str], None]) -> dict:
    """Write summary.json, timeseries.npz and plot.png; print the summary; return it."""
    missing = [k for k in REQUIRED_KEYS if k not in summary]
    if missing:
        raise ValueError(f"summary lacks the required keys {missing}")
    summary = _jsonable(summary)
    with open(os.path.join(out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    series.save(os.path.join(out, "timeseries.npz"))
    import matplotlib

    matplotlib.use("Agg")
    plot(series.arrays(), os.path.join(out, "plot.png"))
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
