"""Stepping in place on randomized plants: the sagittal step-to-step oscillation and the pelvis yaw (issue #31).

    python benchmarks/inplace_oscillation.py runs/sweep/runs/*/            # run folders (walk.py results)
    python benchmarks/inplace_oscillation.py --window 4 11.5 DIR [DIR ...]

For each run folder (its ``timeseries.npz``), over the window (default 4-11.5 s: E1's first
plateau after the launch, in place):

* ``sag_v_std``: standard deviation of the sagittal COM velocity at the pre-impact states
  (``step_x_sagittal[:, 1]``, m/s) — on the nominal plant 0.001-0.004 m/s;
* ``yaw_range``: peak-to-peak pelvis yaw (deg), ``yaw_step``: mean |change| of the pelvis yaw
  between pre-impact states (deg);
* ``plateau``: the worst plateau error of the run (m/s, from summary.json) and ``fell``.

Reads results only (no simulation). Prints one line a run and writes nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from robots.spatial import base_yaw


def oscillation(run: str, window: tuple[float, float]) -> dict:
    """The figures of one run folder (see the module docstring)."""
    ts = np.load(os.path.join(run, "timeseries.npz"))
    t, q = ts["t"], ts["q"]
    step_t, xs = ts["step_t"], ts["step_x_sagittal"]
    lo, hi = window
    steps = (step_t > lo) & (step_t < hi)
    ticks = (t > lo) & (t < hi)
    yaw = np.degrees(np.unwrap(base_yaw(q)))  # (N,) deg
    yaw_pre = yaw[np.clip(np.searchsorted(t, step_t[steps]), 0, len(t) - 1)]
    out = {"run": os.path.basename(os.path.normpath(run)),
           "sag_v_std": float(xs[steps, 1].std()) if steps.sum() > 1 else math.nan,
           "yaw_range": float(np.ptp(yaw[ticks])) if ticks.any() else math.nan,
           "yaw_step": float(np.abs(np.diff(yaw_pre)).mean()) if len(yaw_pre) > 1 else math.nan}
    try:
        with open(os.path.join(run, "summary.json")) as fh:
            s = json.load(fh)
        errs = [abs(e) for p in s.get("plateaus") or [] if p.get("error") for e in p["error"] if e is not None]
        out.update(fell=bool(s.get("fell")), plateau=max(errs) if errs else math.nan)
    except (OSError, ValueError):
        out.update(fell=None, plateau=math.nan)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="+", help="walk.py result folders")
    p.add_argument("--window", nargs=2, type=float, default=(4.0, 11.5), metavar=("T0", "T1"),
                   help="time window, s (default 4 11.5)")
    args = p.parse_args(argv)
    if not args.window[0] < args.window[1]:
        p.error(f"--window must be increasing, got {args.window[0]:g} {args.window[1]:g}")
    missing = [r for r in args.runs if not os.path.isfile(os.path.join(r, "timeseries.npz"))]
    if missing:
        p.error(f"no timeseries.npz in {missing[0]!r}")
    print(f"{'run':44s} {'sag_v_std':>9s} {'yaw_range':>9s} {'yaw_step':>8s} {'plateau':>7s}  fell")
    for r in args.runs:
        o = oscillation(r, tuple(args.window))
        print(f"{o['run']:44s} {o['sag_v_std']:9.3f} {o['yaw_range']:9.2f} {o['yaw_step']:8.2f} "
              f"{o['plateau']:7.3f}  {o['fell']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
