"""The paper's disturbance experiments (E2-E7): every stepping controller on the same plant.

    python examples/experiment.py e2                       # 10 kg box on the pelvis, MuJoCo
    python examples/experiment.py e4 --backend pybullet    # +0.4 m/s forward velocity bias
    python examples/experiment.py e5 --forces 25 50 100    # drag while stepping in place
    python examples/experiment.py e7 --jobs 2              # adaptation gain sweep, 2 runs at a time

Each experiment is a list of runs of ``examples/walk.py`` (one per controller, per force,
slope or gain), written to ``DIR/<run>/``; this script adds what the experiment measures to
``DIR/summary.json`` (``runs``: one entry per run with its plateau errors and metrics),
``DIR/timeseries.npz`` (velocity from foot placement per run) and ``DIR/plot.png``. The
controller never knows the disturbance. ``fell`` is true if any run fell (H-LIP is expected
to in some of them: that is the paper's point, reported, not hidden).
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import walk  # noqa: E402
from harness.cli import CONTROLLERS, add_plant_arguments, nonnegative_float, parser, plant_draw, plant_options, positive_float, positive_int
from harness.recorder import TimeSeries
from harness.results import RunGuard, WallClock, exit_status, finish, run_dir
from runner import _worker_init, stop_workers  # noqa: E402
FORWARD = "0:0:10,0.5:0:10,1.0:0:10"  # the forward plateaus of E1


@dataclass
class Run:
    """One walk of an experiment: a label, the stepping controller and walk.py arguments."""

    label: str
    controller: str
    args: list[str] = field(default_factory=list)


def experiment_runs(name: str, controllers: tuple[str, ...], forces: list[float], gammas: list[float]) -> list[Run]:
    """The runs of experiment ``name`` (E2-E7 of the paper, see docs in README)."""
    if name == "e2":  # heavy load: 10 kg box on the pelvis (30 % of the robot)
        return [Run(c, c, ["--payload", "10", "--profile", FORWARD]) for c in controllers]
    if name == "e3":  # leg link masses and inertias x2.5 (33.3 -> 45.2 kg)
        return [Run(c, c, ["--leg-scale", "2.5", "--profile", FORWARD]) for c in controllers]
    if name == "e4":  # +0.4 m/s on the forward COM velocity estimate
        return [Run(c, c, ["--velocity-bias", "0.4", "--profile", "1.0:0:20"]) for c in controllers]
    if name == "e5":  # drag ramped 0 -> F over 5 s while stepping in place (sagittal and lateral)
        runs = []
        for f in forces:
            for axis, drag in (("x", f"{f}:0"), ("y", f"0:{f}")):
                if axis == "y" and f > 50:  # the paper goes to 50 N sideways
                    continue
                runs += [Run(f"{c}-F{axis}{f:g}", c, ["--drag", drag, "--profile", "0:0:30"]) for c in controllers]
        return runs
    if name == "e6":  # slopes: the floor descends (+) or rises (-) along the walking direction
        return [Run(f"{c}-slope{s:+g}", c, ["--slope", f"{s}", "--profile", FORWARD])
                for s in (0.1, -0.1) for c in controllers]
    if name == "e7":  # adaptation gain sweep (adaptive controllers only)
        return [Run(f"{c}-gamma{g:g}", c, ["--gamma", f"{g}", "--profile", FORWARD])
                for g in gammas for c in controllers if c != "hlip"]
    raise ValueError(f"unknown experiment {name!r}; choose one of {list(EXPERIMENTS)}")


EXPERIMENTS = {
    "e2": "heavy load: unknown 10 kg box on the pelvis",
    "e3": "leg masses and inertias x2.5, controller model unchanged",
    "e4": "+0.4 m/s bias on the forward velocity estimate",
    "e5": "horizontal drag on the pelvis, ramped in over 5 s, stepping in place",
    "e6": "slopes of +-0.1 rad (swing foot parallel to the stance foot)",
    "e7": "adaptation gain sweep",
}


def run_metrics(z: Mapping[str, np.ndarray]) -> dict:
    """What the experiments read from one run's step records (``z``: its timeseries.npz).

    ``last_window``: commanded and actual forward step, and the walked period, averaged over the
    last 3 s (E3: state tracking brings the commanded step to u*, output tracking the actual
    one); ``drift``: distance from the first to the last foothold over the elapsed time,
    over steps 0-80 and 80-100 (E5's metric, m/s).
    """
    out: dict = {}
    if "step_t" not in z or len(z["step_t"]) < 4:
        return out
    t, fh = z["step_t"], z["step_foothold"][:, :2]
    last = t >= t[-1] - walk.WINDOW
    period = float(np.mean(np.diff(t[last]))) if last.sum() > 1 else None
    out["last_window"] = {"u_cmd_x": float(z["step_u_cmd"][last, 0].mean()),
                          "u_actual_x": float(z["step_u_actual"][last, 0].mean()), "period_s": period}
    drift = {}
    for a, b in ((0, 80), (80, 100)):
        if len(t) > b:
            drift[f"steps_{a}_{b}"] = (np.linalg.norm(fh[b] - fh[a]) / (t[b] - t[a])).item()
    out["drift_m_per_s"] = drift
    return out


def e4_fixed_point(z: Mapping[str, np.ndarray], res: dict, v_des: float = 1.0, bias: float = 0.4) -> dict:
    """E4 check: H-LIP's steady velocity error under the estimation bias, the paper's fixed-point
    formula (planners.bias_fixed_point) against the simulated one.

    The formula is evaluated with the controller's H-LIP model (the paper's prediction) and with
    the sagittal S2S model identified from the run's own steps (least squares of the next
    pre-impact state on ``[x, u, 1]``), both at the measured step period and with the run's gain.
    """
    import planners

    out: dict = {"bias_m_per_s": bias}
    if "step_t" not in z or len(z["step_t"]) < 20:
        return out
    T, z0 = res.get("t_ssp", 0.3), res.get("z0", 0.75)
    period = res.get("mean_step_duration_s") or T
    hlip = planners.HLIPModel(z0, T)
    model = hlip.model
    gain = planners.lqr_gain(model.A, model.B) if res.get("gain", "lqr") == "lqr" else hlip.deadbeat_gain
    orbit = hlip.p1_orbit(v_des * period / T)  # the controller plans u* = v T_measured (walking.py)
    _, u_e = planners.bias_fixed_point(model, gain, orbit.x, orbit.u, np.array([0.0, bias]))
    out["formula_hlip_model_error"] = u_e / period - v_des
    x, u = z["step_x_sagittal"], z["step_u_actual"][:, 0]
    keep = slice(len(x) // 3, None)  # the steady part
    phi = np.column_stack([x[keep][:-1], u[keep][:-1], np.ones(len(x[keep]) - 1)])
    theta, *_ = np.linalg.lstsq(phi, x[keep][1:], rcond=None)
    fitted = planners.S2SModel(theta[:2].T, theta[2], theta[3])
    _, u_f = planners.bias_fixed_point(fitted, gain, orbit.x, orbit.u, np.array([0.0, bias]))
    out["formula_identified_model_error"] = u_f / period - v_des
    last = res.get("plateaus") or [{}]
    out["simulated_error"] = (last[-1].get("error") or [None])[0]
    return out


def plot(series: dict[str, np.ndarray], path: str) -> None:
    import matplotlib.pyplot as plt

    labels = [k[3:] for k in series if k.startswith("vx_")]
    fig, ax = plt.subplots(2, 1, figsize=(10, 8), sharex=True)
    for lab in labels:
        t = series.get(f"t_{lab}", np.zeros(0))
        if len(t):
            ax[0].plot(t, series[f"vx_{lab}"], ".-", ms=3, label=lab)
            ax[1].plot(t, series[f"vy_{lab}"], ".-", ms=3, label=lab)
    ax[0].set_ylabel("vx from foot placement (m/s)")
    ax[1].set_ylabel("vy from foot placement (m/s)")
    ax[1].set_xlabel("time (s)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    p = parser("experiment", __doc__.splitlines()[0], default_duration=0.0)
    p.add_argument("experiment", choices=sorted(EXPERIMENTS), help="which experiment")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="stepping controllers to compare (default: all)")
    p.add_argument("--forces", nargs="+", type=nonnegative_float, default=[25.0, 50.0, 75.0, 100.0],
                   help="E5 drag forces, N (lateral runs up to 50 N)")
    p.add_argument("--gammas", nargs="+", type=positive_float, default=[0.05, 0.2, 0.5, 1.0],
                   help="E7 adaptation gains")
    p.add_argument("--jobs", type=positive_int, default=1, help="runs in parallel (no --viz then)")
    add_plant_arguments(p)
    args = p.parse_args(argv)
    plant_draw(args, p)  # checked here; each run draws it again from the same seed
    plant_options(args, p)
    if args.viz and args.jobs > 1:
        p.error("--viz needs --jobs 1 (one live view at a time)")
    if max(args.forces) > 1000.0:
        p.error(f"--forces must be <= 1000 N, got {max(args.forces):g}")
    runs = experiment_runs(args.experiment, tuple(args.controllers), args.forces, args.gammas)
    if not runs:
        p.error(f"{args.experiment} has no runs for --controllers {' '.join(args.controllers)}")
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    out = run_dir(args)
    common = ["--robot", args.robot, "--backend", args.backend, "--seed", str(args.seed)]
    if args.plant_seed is not None:
        common += ["--plant-seed", str(args.plant_seed), "--plant-factors", args.plant_factors,
                   "--plant-scale", f"{args.plant_scale:g}"]
    if args.plant:
        common += ["--plant", args.plant, "--plant-map", args.plant_map]
    if args.duration:
        common += ["--duration", str(args.duration)]
    if args.viz:
        common += ["--viz", args.viz]
    if args.overwrite:
        common += ["--overwrite"]
    argvs = {r.label: [*common, "--controller", r.controller, *r.args, "--out", os.path.join(out, r.label)] for r in runs}
    clock = WallClock()
    results: dict[str, dict] = {}
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        if args.jobs == 1:
            guard.running(f"running {len(runs)} runs of {args.experiment} -> {out}")
            for r in runs:
                guard.check()
                results[r.label] = res = walk.main(argvs[r.label])
                if res.get("status") == "interrupted":  # the run took the signal: stop the experiment too
                    raise KeyboardInterrupt(res.get("message") or "interrupted")
        else:
            # waiting on the workers: a signal stops it at once
            guard.running(f"running {len(runs)} runs of {args.experiment}, {args.jobs} at a time -> {out}", defer=False)
            futures = {}
            try:
                with ProcessPoolExecutor(args.jobs, initializer=_worker_init) as pool:
                    futures = {pool.submit(walk.main, argvs[r.label]): r.label for r in runs}
                    try:
                        for f in as_completed(futures):
                            results[futures[f]] = f.result()
                    except BaseException:
                        stop_workers(pool, futures)  # each running walk writes its results, then the pool closes
                        raise
            finally:
                for f, label in futures.items():
                    if label not in results and f.done() and not f.cancelled() and f.exception() is None:
                        results[label] = f.result()
    wall = clock.elapsed()
    for r in runs:  # a run whose worker ended early may still have written its folder
        path = os.path.join(out, r.label, "summary.json")
        if r.label not in results and os.path.isfile(path):
            with open(path) as fh:
                results[r.label] = json.load(fh)
    series = TimeSeries()
    entries = []
    for r in runs:
        res = results.get(r.label)
        if res is None:
            entries.append({"label": r.label, "controller": r.controller, "args": r.args, "status": "not run",
                            "fell": False, "sim_time_s": 0.0, "plateaus": []})
            continue
        path = os.path.join(out, r.label, "timeseries.npz")
        z = dict(np.load(path)) if os.path.isfile(path) else {}
        t, v = (walk.foot_placement_velocity(z["step_t"], z["step_foothold"]) if "step_t" in z
                else (np.zeros(0), np.zeros((0, 2))))
        for k in range(len(t)):
            series.add(**{f"t_{r.label}": t[k], f"vx_{r.label}": v[k, 0], f"vy_{r.label}": v[k, 1]})
        entries.append({"label": r.label, "controller": r.controller, "args": r.args, "status": res.get("status"),
                        **({"message": res["message"]} if res.get("message") else {}), "fell": bool(res.get("fell")),
                        "sim_time_s": res.get("sim_time_s") or 0.0, "plateaus": res.get("plateaus") or [],
                        **run_metrics(z),
                        **({"fixed_point": e4_fixed_point(z, res)} if args.experiment == "e4" and r.controller == "hlip"
                           else {})})
    done = [results[r.label] for r in runs if r.label in results]
    status = guard.fields()
    failed = [e for e in entries if e["status"] == "error"]
    if guard.status in ("completed", "fell") and failed:
        status = {"status": "error", "message": f"{len(failed)} run(s) failed: " +
                  "; ".join(f"{e['label']}: {e.get('message')}" for e in failed[:3])}
    elif guard.status in ("completed", "fell"):
        status = {"status": "fell" if any(e["fell"] for e in entries) else "completed"}
    sim_time = float(sum(r.get("sim_time_s") or 0.0 for r in done))
    summary = {
        "experiment": args.experiment, "description": EXPERIMENTS[args.experiment], "backend": args.backend,
        "fell": any(e["fell"] for e in entries), **status, "sim_time_s": sim_time, "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else 0.0, "ticks": int(sum(r.get("ticks") or 0 for r in done)),
        "qp_failures": int(sum(r.get("qp_failures") or 0 for r in done)),
        "runs_planned": len(runs), "runs_done": sum(e["status"] not in ("not run",) for e in entries), "runs": entries,
    }
    summary = finish(out, summary, series, plot)
    print(f"\n{args.experiment}: {EXPERIMENTS[args.experiment]} ({args.backend})")
    for e in entries:
        errs = " ".join("--" if pl["error"] is None else f"{pl['error'][0]:+.3f}/{pl['error'][1]:+.3f}"
                        for pl in e["plateaus"])
        drift = " ".join(f"drift {k} {v:.3f}" for k, v in e.get("drift_m_per_s", {}).items()) if args.experiment == "e5" else ""
        print(f"  {e['label']:28s} {e['status']:11s} fell={str(e['fell']):5s} errors {errs}  {drift}")
    return summary


if __name__ == "__main__":
    sys.exit(exit_status(main()))
