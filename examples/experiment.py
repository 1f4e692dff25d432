"""The paper's disturbance experiments (E2-E7): every stepping controller on the same plant.

    python examples/experiment.py all --quick --out DIR    # E1-E7, MuJoCo, one seed: DIR/report.md
    python examples/experiment.py all --backend mujoco pybullet --seeds 5 --jobs 2 --out DIR
    python examples/experiment.py e2                       # 10 kg box on the pelvis, MuJoCo
    python examples/experiment.py e4 --backend pybullet    # +0.4 m/s forward velocity bias
    python examples/experiment.py e5 --forces 100 50 -50   # drag while stepping in place (< 0: backward, right)
    python examples/experiment.py e7 --jobs 2              # adaptation gain sweep, 2 runs at a time

Each experiment is a list of runs of ``examples/walk.py`` (harness.experiments: one per
controller, per force, slope or gain), each a child process (harness.batch) written to
``DIR/<run>/``; this script adds what the experiment measures to ``DIR/summary.json`` (``runs``: one entry per run with its plateau errors and metrics),
``DIR/timeseries.npz`` (velocity from foot placement per run) and ``DIR/plot.png``. The
controller never knows the disturbance. ``fell`` is true if any run fell (H-LIP is expected
to in some of them: that is the paper's point, reported, not hidden).

``DIR/batch.json`` records the run-shaping options: the same command again into ``DIR``
(after a stop, a crash or a SIGKILL) keeps the runs that finished and runs the others;
other options are refused, naming them (``--overwrite`` starts afresh); more controllers
extend the experiment.
"""

from __future__ import annotations

import os
import sys
import time

from harness.cli import (CONTROLLERS, SEED_LIMIT, add_plant_arguments, add_plot_argument, bounded_float,
                         check_run_count, finite_float, parser, plant_draw, plant_options, positive_int, refuse, setup_logging)

import numpy as np  # noqa: E402

from harness.batch import (LocalPool, RunSpec, code_version, file_digest, finished_runs, open_batch,  # noqa: E402
                           register_runs, resume_line)
from harness.experiments import EXPERIMENTS, e4_fixed_point, experiment_runs, run_metrics  # noqa: E402
from harness.metrics import foot_placement_velocity  # noqa: E402
from harness.recorder import TimeSeries  # noqa: E402
from harness.files import write_json  # noqa: E402
from harness.results import RunGuard, WallClock, exit_status, finish, read_summary  # noqa: E402

WALK = os.path.join(os.path.dirname(os.path.abspath(__file__)), "walk.py")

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
        if a.get_legend_handles_labels()[0]:  # (no run with steps: no legend, no warning)
            a.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["all"]:
        return main_all(argv)
    p = parser("experiment", __doc__.splitlines()[0], default_duration=0.0)
    p.add_argument("experiment", choices=[*sorted(EXPERIMENTS), "all"],
                   help="which experiment; all: E1-E7 and the paper report (experiment.py all --help)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="stepping controllers to compare (default: all)")
    p.add_argument("--forces", nargs="+", type=finite_float, default=[25.0, 50.0, 75.0, 100.0, -25.0, -50.0],
                   help="E5 drag forces, N: > 0 forward and to the left, < 0 backward and to the right "
                        "(lateral runs up to 50 N either way; default %(default)s)")
    p.add_argument("--gammas", nargs="+", type=bounded_float(0.0, 10.0, low_open=True), default=[0.05, 0.2, 0.5, 1.0],
                   help="E7 adaptation gains")
    p.add_argument("--jobs", type=positive_int, default=1, help="runs in parallel (no --viz then)")
    add_plant_arguments(p)
    args = p.parse_args(argv)
    if args.experiment == "all":
        p.error("'all' comes first: experiment.py all [options] (experiment.py all --help)")
    plant_draw(args, p)  # checked here; each run draws it again from the same seed
    plant_options(args, p)
    if args.viz and args.jobs > 1:
        p.error("--viz needs --jobs 1 (one live view at a time)")
    bad = [f for f in args.forces if f == 0.0 or abs(f) > 1000.0]
    if bad:
        p.error(f"--forces must be nonzero and within +-1000 N, got {bad[0]:g}")
    runs = experiment_runs(args.experiment, tuple(args.controllers), args.forces, args.gammas)
    if not runs:
        p.error(f"{args.experiment} has no runs for --controllers {' '.join(args.controllers)}")
    setup_logging()
    out = open_batch(args, "experiment", run_options(args), extent={"controllers": list(args.controllers)},
                     owned=[r.label for r in runs], extra=())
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
    # (overwrite: a run folder left unfinished by a stopped or killed experiment is run again)
    specs = {r.label: RunSpec("walk", (*common, "--controller", r.controller, *r.args), os.path.join(out, r.label),
                              labels={"label": r.label}, script=WALK, overwrite=True) for r in runs}
    clock = WallClock()
    results: dict[str, dict] = {}
    register_runs(specs.values())
    finished, rerun = finished_runs(list(specs.values()))  # resuming: runs finished before, each re-checked, kept
    for r in runs:
        done = finished.get(specs[r.label].out)
        if done is not None:
            results[r.label] = {**done, "labels": {"label": r.label}}
    line = resume_line(len(results), len(runs), rerun)
    if line:
        print(line, flush=True)
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        # waiting on the runs (child processes): a signal stops them at once, each writes its folder
        at_a_time = f", {args.jobs} at a time" if args.jobs > 1 else ""
        guard.running(f"running {len(runs)} runs of {args.experiment}{at_a_time} -> {out}", defer=False)
        todo = [specs[r.label] for r in runs if r.label not in results]
        for rec in LocalPool(args.jobs, capture=False).run(todo):
            results[rec["labels"]["label"]] = rec
            if rec.get("status") == "interrupted":  # the run took the signal: stop the experiment too
                raise KeyboardInterrupt(rec.get("message") or "interrupted")
    wall = clock.elapsed()
    for r in runs:  # a run stopped with the experiment has written its folder
        if r.label not in results:
            done = read_summary(os.path.join(out, r.label))
            if done is not None:
                results[r.label] = done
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
        t, v = (foot_placement_velocity(z["step_t"], z["step_foothold"]) if "step_t" in z
                else (np.zeros(0), np.zeros((0, 2))))
        for k in range(len(t)):
            series.add(**{f"t_{r.label}": t[k], f"vx_{r.label}": v[k, 0], f"vy_{r.label}": v[k, 1]})
        entries.append({"label": r.label, "controller": r.controller, "args": r.args, "status": res.get("status"),
                        **({"message": res["message"]} if res.get("message") else {}), "fell": bool(res.get("fell")),
                        "sim_time_s": res.get("sim_time_s") or 0.0, "plateaus": res.get("plateaus") or [],
                        "quality": res.get("quality"),  # the run's walking quality (harness.quality)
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


def main_all(argv: list[str]) -> dict:
    """``experiment.py all``: E1-E7 of the paper for the three controllers on each engine and
    seed, resumable, and the report (harness.paper, harness.paper_report).

    Each run is ``examples/walk.py`` in ``DIR/runs/<engine>/seed<N>/<run>/``. ``DIR/batch.json``
    records the form (``--quick``, ``--duration``): the same command again, or one with more
    engines, seeds or controllers, runs only what is not finished (a full report may span
    sessions; the code versions are recorded, not compared). ``DIR/report.md``,
    ``DIR/report.json`` and ``DIR/figures/eN.png`` cover every finished run in the folder.
    """
    from harness.batch import run_all
    from harness.paper import paper_runs
    from harness.paper_report import build_report, markdown, overlay_figures, run_folder

    p = parser("experiment", "E1-E7 of the paper for the three stepping controllers on each engine and seed, "
               "and the paper report (DIR/report.md, DIR/report.json, DIR/figures/)", default_duration=0.0,
               many_backends=True)
    p.add_argument("experiment", choices=["all"], help="all: E1-E7 and the report")
    p.add_argument("--seeds", type=positive_int, default=1,
                   help="seeds --seed .. --seed + N - 1 (0: nominal; N > 0: launch perturbation and sensor noise)")
    p.add_argument("--quick", action="store_true", help="shorter plateaus, fewer forces and gains (CI-sized)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS,
                   help="stepping controllers (default: all)")
    p.add_argument("--jobs", type=positive_int, default=1, help="runs in parallel on this machine")
    p.add_argument("--ray", nargs="?", const="__local__", default=None, metavar="ADDRESS",
                   help="run on Ray: no ADDRESS = a Ray instance here with --jobs CPUs, else a cluster")
    p.add_argument("--report-only", action="store_true", help="write the report of the runs finished, run nothing")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_plot_argument(p, batch=True)
    args = p.parse_args(argv)
    if args.viz:
        p.error("--viz: all runs many walks; view one with experiment.py eN --viz or walk.py --viz")
    if args.seed + args.seeds > SEED_LIMIT:
        p.error(f"--seed {args.seed} + --seeds {args.seeds}: seeds must stay below 2^32")
    engines = list(dict.fromkeys(args.backend))
    controllers = tuple(c for c in CONTROLLERS if c in args.controllers)
    runs = paper_runs(controllers, quick=args.quick)
    check_run_count(p, len(engines) * args.seeds * len(runs),
                    f"{len(engines)} engines x --seeds {args.seeds} x {len(runs)} runs of E1-E7")
    if args.ray is not None:
        import importlib.util

        from harness.batch import check_ray_address

        if importlib.util.find_spec("ray") is None:
            p.error("--ray needs Ray: pip install 'stepwise[ray]' (or pip install ray)")
        if args.ray != "__local__" and not args.report_only:  # refused now, in seconds, before any folder
            try:
                check_ray_address(args.ray)
            except RuntimeError as err:
                refuse(str(err))
    setup_logging()
    seeds = list(range(args.seed, args.seed + args.seeds))
    pool = None
    if args.ray and not args.report_only:  # Ray set up (or refused, one line) before any folder is made
        from harness.batch import open_ray_pool

        pool = open_ray_pool(None if args.ray == "__local__" else args.ray, args.jobs)
    options = {"quick": args.quick, "duration": args.duration or None, "robot": args.robot}
    extent = {"engines": engines, "seeds": seeds, "controllers": list(controllers), "code_versions": [code_version()]}
    try:
        out = open_batch(args, "paper", options, extent=extent, owned=["runs"],
                         extra=("report.json", "report.md", "figures"))
    except BaseException:
        if pool is not None:
            pool.close()
        raise
    from harness.batch import read_manifest

    ext = (read_manifest(out) or {}).get("extent") or extent  # every engine, seed and controller run in DIR
    all_runs = paper_runs(tuple(c for c in CONTROLLERS if c in ext.get("controllers", controllers)), quick=args.quick)
    extra = (["--duration", str(args.duration)] if args.duration else []) + (["--no-plot"] if args.no_plot else [])
    specs = [RunSpec("walk", ("--robot", args.robot, "--backend", e, "--seed", str(s), "--controller", r.controller,
                              *r.args, *extra), run_folder(out, e, s, r),
                     labels={"experiment": r.experiment, "variant": r.variant, "controller": r.controller,
                             "engine": e, "seed": s, "label": r.label}, script=WALK, overwrite=True)
             for e in engines for s in seeds for r in runs]
    clock = WallClock()
    records: list[dict] = []
    with RunGuard() as guard:
        guard.check()
        where = f"Ray {args.ray}" if args.ray else f"{args.jobs} at a time"
        guard.running(f"{len(specs)} runs of E1-E7 ({'quick' if args.quick else 'full'}; {', '.join(engines)}; seeds "
                      f"{', '.join(map(str, seeds))}; {where}) -> {out}", defer=False)
        if not args.report_only:
            pool = pool or LocalPool(args.jobs)
            try:
                records = run_all(specs, pool, progress=not args.no_progress)
            except KeyboardInterrupt as exc:
                records = getattr(exc, "records", [])
                raise
            finally:
                pool.close()
    if guard.status == "interrupted":  # the runs that ended as the batch stopped have written their folders
        seen = {r["out"] for r in records}
        for s in specs:
            done = read_summary(s.out) if s.out not in seen else None
            if done is not None and done.get("status") in ("completed", "fell", "interrupted", "error"):
                records.append({**done, "labels": dict(s.labels), "out": s.out, "command": s.command()})
    wall = clock.elapsed()
    meta = {"date": time.strftime("%Y-%m-%d"), "commit": code_version(), "code_versions": ext.get("code_versions")}
    report = build_report(out, all_runs, ext.get("engines", engines), ext.get("seeds", seeds), args.quick, meta)
    write_json(os.path.join(out, "report.json"), report)
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write(markdown(report))
    overlay_figures(out, report, all_runs, os.path.join(out, "figures"))
    failed = [r for r in records if r.get("status") == "error"]
    status = guard.fields()
    if guard.status in ("completed", "fell"):
        status = ({"status": "error", "message": f"{len(failed)} run(s) failed, e.g. {failed[0]['out']}: "
                   f"{failed[0].get('message')}"} if failed else
                  {"status": "fell" if any(r.get("fell") for r in records) else "completed"})
    sim_time = float(sum(r.get("sim_time_s") or 0.0 for r in records))
    series = TimeSeries()  # one column per experiment: the mean of each of its rows, in report order
    for ex in report["experiments"]:
        for row in ex["results"]:
            series.add(**{f"{ex['id']}_mean": row["mean"] if row["mean"] is not None else np.nan})
    summary = {"experiment": "all", "description": "E1-E7 of the paper and its report", "engines": engines,
               "seeds": seeds, "quick": args.quick, "fell": any(r.get("fell") for r in records), **status,
               "sim_time_s": sim_time, "wall_time_s": wall, "realtime_factor": sim_time / wall if wall > 0 else 0.0,
               "ticks": int(sum(r.get("ticks") or 0 for r in records)),
               "qp_failures": int(sum(r.get("qp_failures") or 0 for r in records)),
               "runs_planned": report["runs_planned"], "runs_done": report["runs_done"],
               "report": os.path.join(out, "report.md"),
               "verdicts": {ex["id"]: [f"{r['engine']}/{r['controller']}/{r['variant'] or '-'}: {r['verdict']}"
                                       for r in ex["results"]] for ex in report["experiments"]}}
    summary = finish(out, summary, series, lambda arrays, path: verdict_plot(report, path))
    print(f"\nE1-E7 ({'quick' if args.quick else 'full'}): {report['runs_done']} of {report['runs_planned']} runs "
          f"finished -> {os.path.join(out, 'report.md')}")
    for ex in report["experiments"]:
        counts: dict[str, int] = {}
        for r in ex["results"]:
            counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
        print(f"  {ex['id']} {ex['title'][:40]:40s} " + ", ".join(f"{v} {n}" for v, n in sorted(counts.items())))
    return summary


VERDICT_CODE = {"reproduced": 2, "converges": 2, "differs": 0, "unstable": 1, "no claim": 1, "not run": 1}


def verdict_plot(report: dict, path: str) -> None:
    """plot.png of ``all``: the verdict of each experiment row (green reproduced, red differs)."""
    import matplotlib.pyplot as plt

    rows = [(f"{ex['id']} {r['variant']}".strip(), f"{r['engine'][:2]}/{r['controller']}", r["verdict"])
            for ex in report["experiments"] for r in ex["results"]]
    ys = list(dict.fromkeys(a for a, _, _ in rows))
    xs = list(dict.fromkeys(b for _, b, _ in rows))
    grid = np.full((len(ys), len(xs)), np.nan)
    for a, b, v in rows:
        grid[ys.index(a), xs.index(b)] = VERDICT_CODE.get(v, 1)
    fig, ax = plt.subplots(figsize=(2 + 1.4 * len(xs), 1 + 0.28 * len(ys)))
    ax.imshow(grid, cmap="RdYlGn", vmin=0, vmax=2, aspect="auto")
    ax.set_xticks(range(len(xs)), xs, rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(len(ys)), ys, fontsize=7)
    ax.set_title("verdicts (green: reproduced or converges, red: differs, yellow: no claim, unstable)")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def run_options(args) -> dict:
    """The run-shaping options of this experiment (its manifest): a resume must repeat them."""
    def digest(path):
        return None if path is None else {"name": os.path.basename(path), "sha256": file_digest(path)}

    options = {"experiment": args.experiment, "robot": args.robot, "backend": args.backend,
               "duration": args.duration or None, "seed": args.seed, "plant_seed": args.plant_seed,
               "plant_factors": args.plant_factors if args.plant_seed is not None else None,
               "plant_scale": args.plant_scale if args.plant_seed is not None else None,
               "plant_file": digest(args.plant), "plant_map": digest(args.plant_map), "code_version": code_version()}
    if args.experiment == "e5":
        options["forces"] = list(args.forces)
    if args.experiment == "e7":
        options["gammas"] = list(args.gammas)
    return options


if __name__ == "__main__":
    sys.exit(exit_status(main()))
