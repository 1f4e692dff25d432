"""Robustness sweep: N plants x stepping controllers x scenarios, each run a walk.py result folder.

    python examples/sweep.py --plants 20 --jobs 2                      # E1 on 20 randomized plants
    python examples/sweep.py --plants 100 --backend pybullet --jobs 2
    python examples/sweep.py --plants 10 --each-factor                 # every factor of model error alone
    python examples/sweep.py --random-plants 100 --scenarios start --jobs 2   # 100 fresh plants, the start of E1
    python examples/sweep.py --random-plants 24 --draw-seed 7 --controllers hlip --duration 5   # a reproducible draw
    python examples/sweep.py --plants 10 --scenarios e1 e2 e5 push --ray auto   # on a Ray cluster
    python examples/sweep.py --plants 3 --controllers hlip adaptive-state --duration 5 --ray   # Ray on this machine

The controller always runs the nominal model; plant ``k`` is ``robots.draw_plant(k)`` (all
factors of model error drawn together, moderate ranges; ``--factors`` picks some,
``--each-factor`` runs each alone). ``--random-plants N`` draws N fresh plant seeds from
[10^4, 10^7) (harness.sweeps.draw_plant_seeds) with a draw seed: ``--draw-seed S``, else
``--seed`` when given, else the clock; the seeds and the draw seed are printed and recorded
(``report.json`` ``plant_draw``, each group's ``plant_seeds`` and ``fell_plant_seeds``), and a
resume must repeat the draw seed. Scenario ``start`` is the start of E1 (settle, launch and
its first plateau, stepping in place). Each run is ``examples/walk.py`` writing
``DIR/runs/<scenario>-<controller>-<plant>/``; runs already finished are skipped, so a
sweep resumes where it stopped. ``DIR/batch.json`` records the run-shaping options (backend,
robot, duration, seed, scenarios, plateau, factors, plant scale, safeguards, your plant
file and map by content hash, the code version): a resume with others is refused, naming
them (``--overwrite`` starts afresh); more plants or controllers extend the sweep. The report (``DIR/report.json``, ``DIR/summary.json``,
``DIR/plot.png``): per controller and scenario (and factor), the fall rate with a 95 %
Wilson interval, the median and 95th percentile of each run's worst plateau error, the
share of runs within 0.05 m/s, the plants where an adaptive controller fell and H-LIP did
not, and the worst plants with the command that replays each one.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # the runs are the parallelism
    os.environ.setdefault(_var, "1")

import importlib.util  # noqa: E402
import sys  # noqa: E402

from harness.cli import (CONTROLLERS, SEED_LIMIT, add_plot_argument, bounded_float, check_plant_fit,  # noqa: E402
                         check_run_count, nonnegative_int, parser, plant_scale, positive_int, refuse, seed, setup_logging)

import numpy as np  # noqa: E402

from harness.batch import (NOT_RUN, LocalPool, RunSpec, check_ray_address, code_version, file_digest,  # noqa: E402
                           not_run_record, open_batch, open_ray_pool, run_all)
from harness.recorder import TimeSeries  # noqa: E402
from harness.results import RunGuard, WallClock, exit_status, finish, read_summary, write_json  # noqa: E402
from harness.sweeps import (ERROR_TARGET, RANDOM_PLANT_RANGE, SCENARIOS, clock_seed, draw_plant_seeds,  # noqa: E402
                            report, scenario_args, worst_plateau_error)
from robots.randomize import FACTORS  # noqa: E402  (numpy only)

WALK = os.path.join(os.path.dirname(os.path.abspath(__file__)), "walk.py")
def make_specs(args, out: str) -> list[RunSpec]:
    """The run list: plants x controllers x scenarios (x factors with --each-factor)."""
    seeds = list(args.plant_seeds) if args.plant_seeds else list(range(args.first_plant, args.first_plant + args.plants))
    factor_sets = [(f, f) for f in FACTORS] if args.each_factor else [("all" if args.factors == "all" else args.factors,
                                                                       args.factors)]
    plants: list[tuple[str, list[str], dict]] = []
    if args.nominal:
        plants.append(("nominal", [], {"plant": "nominal", "factor": "none", "plant_seed": None}))
    if args.plant:
        plants.append(("user", ["--plant", os.path.abspath(args.plant), "--plant-map", os.path.abspath(args.plant_map)],
                       {"plant": "user:" + os.path.basename(args.plant), "factor": "user-plant", "plant_seed": None}))
    for factor_label, factors in factor_sets if args.plants > 0 or args.plant_seeds else []:
        for s in seeds:
            tag = f"plant{s}" if factor_label == "all" else f"plant{s}-{factor_label.replace(',', '+')}"
            plants.append((tag, ["--plant-seed", str(s), "--plant-factors", factors, "--plant-scale", f"{args.plant_scale:g}"],
                           {"plant": tag, "factor": factor_label, "plant_seed": s}))
    specs = []
    common = ["--robot", args.robot, "--backend", args.backend, "--seed", str(args.seed), "--safeguards", args.safeguards]
    if args.duration:
        common += ["--duration", f"{args.duration:g}"]
    if args.no_plot:
        common += ["--no-plot"]
    for scenario in args.scenarios:  # plant by plant, so a partial sweep compares controllers on the same plants
        for tag, plant_args, labels in plants:
            for controller in args.controllers:
                argv = (*common, "--controller", controller, *scenario_args(scenario, args.plateau), *plant_args)
                specs.append(RunSpec("walk", argv, os.path.join(out, "runs", f"{scenario}-{controller}-{tag}"),
                                     {"controller": controller, "scenario": scenario, **labels}, script=WALK))
    return specs


def plot(series: dict[str, np.ndarray], path: str) -> None:
    import matplotlib.pyplot as plt

    labels = sorted({k[4:] for k in series if k.startswith("err_")} | {k[6:] for k in series if k.startswith("falls_")})
    fig, ax = plt.subplots(1, 1, figsize=(max(6, 1.2 * len(labels) + 2), 5))
    data = [series.get(f"err_{lab}", np.zeros(0)) for lab in labels]
    if data:
        ax.boxplot(data, whis=(5, 95), showfliers=True)
        falls = [int(series[f"falls_{lab}"].sum()) if f"falls_{lab}" in series else 0 for lab in labels]
        ax.set_xticks(range(1, len(labels) + 1), [lab.replace("|", "\n") + f"\n{n} fell" for lab, n in zip(labels, falls)],
                      fontsize=7)
        for i, d in enumerate(data, start=1):
            ax.plot(np.full(len(d), i) + np.random.default_rng(i).uniform(-0.15, 0.15, len(d)), d, ".", ms=3, alpha=0.5)
    ax.axhline(ERROR_TARGET, color="r", ls="--", lw=1, label=f"{ERROR_TARGET} m/s")
    ax.set_ylabel("worst plateau |error| per run, m/s (runs that did not fall)")
    ax.set_title("velocity error distributions (whiskers 5-95 %)")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv: list[str] | None = None) -> dict:
    p = parser("sweep", __doc__.splitlines()[0], default_duration=0.0)
    p.add_argument("--plants", type=nonnegative_int, default=10, help="number of randomized plants (seeds first..first+N-1)")
    p.add_argument("--first-plant", type=seed, default=0, help="seed of the first plant")
    p.add_argument("--plant-seeds", type=seed, nargs="+", default=None,
                   help="explicit plant seeds (instead of --plants)")
    p.add_argument("--random-plants", type=positive_int, default=None, metavar="N",
                   help=f"draw N fresh plant seeds from [{RANDOM_PLANT_RANGE[0]}, {RANDOM_PLANT_RANGE[1]}) "
                        "(instead of --plants; the draw: --draw-seed, else --seed when given, else the clock)")
    p.add_argument("--draw-seed", type=seed, default=None, metavar="S",
                   help="seed of the --random-plants draw (reproducible; the runs' --seed is not changed)")
    p.add_argument("--factors", default="all", help="factors drawn together, 'all' or comma-separated names")
    p.add_argument("--each-factor", action="store_true", help="run every factor alone (one group per factor)")
    p.add_argument("--plant-scale", type=plant_scale, default=1.0, help="scale of the randomization ranges (at most 3)")
    p.add_argument("--nominal", action="store_true", help="add the nominal plant")
    p.add_argument("--plant", default=None, metavar="FILE", help="add your own plant file (MJCF; with --plant-map)")
    p.add_argument("--plant-map", default=None, metavar="MAP", help="map TOML of --plant (docs/user-plant.md)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    p.add_argument("--scenarios", nargs="+", default=["e1"], choices=sorted(SCENARIOS))
    p.add_argument("--plateau", type=bounded_float(0.0, 1e4, " s", low_open=True), default=10.0,
                   help="plateau length of the profiles, s")
    p.add_argument("--safeguards", default="on", choices=("on", "off"), help="learning safeguards (default on)")
    p.add_argument("--jobs", type=positive_int, default=None, help="local worker processes (default: CPU count)")
    p.add_argument("--ray", nargs="?", const="__local_mode__", default=None, metavar="ADDRESS",
                   help="run on Ray: no ADDRESS = Ray's local mode (a Ray instance on this machine with --jobs CPUs), "
                        "else a cluster address ('auto', 'ray://host:10001')")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_plot_argument(p, batch=True)
    args = p.parse_args(argv)
    try:
        args.plant_draw = random_plants(args, argv)
    except ValueError as err:
        p.error(str(err))
    if args.plant_draw:
        d = args.plant_draw
        print(f"{d['random_plants']} fresh plant seeds from [{d['range'][0]}, {d['range'][1]}), draw seed "
              f"{d['draw_seed']} ({d['source']}; the same draw: --random-plants {d['random_plants']} --draw-seed "
              f"{d['draw_seed']}): {' '.join(map(str, d['plant_seeds']))}", flush=True)
    if args.plants < 0 or (args.plants == 0 and not (args.plant_seeds or args.nominal or args.plant)):
        p.error(f"--plants must be >= 1 (or 0 with --nominal or --plant), got {args.plants}")
    if (args.plant is None) != (args.plant_map is None):
        p.error("--plant and --plant-map go together")
    for opt, path in (("--plant", args.plant), ("--plant-map", args.plant_map)):
        if path is not None and not os.path.isfile(path):
            p.error(f"{opt} {path!r}: no such file")
    if args.first_plant + args.plants > SEED_LIMIT:
        p.error(f"--first-plant {args.first_plant} + --plants {args.plants}: plant seeds must stay below 2^32")
    if args.plant_seeds:
        twice = sorted({s for s in args.plant_seeds if args.plant_seeds.count(s) > 1})
        if twice:
            p.error(f"--plant-seeds: {', '.join(map(str, twice))} given more than once (each plant runs once)")
    n_plants = (len(args.plant_seeds) if args.plant_seeds else args.plants) * (len(FACTORS) if args.each_factor else 1)
    n_plants += int(bool(args.nominal)) + int(bool(args.plant))
    check_run_count(p, n_plants * len(set(args.controllers)) * len(set(args.scenarios)),
                    f"{'--plant-seeds' if args.plant_seeds else '--plants'}: {n_plants} plants x "
                    f"{len(set(args.controllers))} controllers x {len(set(args.scenarios))} scenarios")
    if args.viz:
        p.error("--viz is not available for sweeps (replay one run with its command instead)")
    if args.factors != "all":
        bad = [f for f in args.factors.split(",") if f not in FACTORS]
        if bad:
            p.error(f"--factors {args.factors!r}: unknown factor(s) {', '.join(map(repr, bad))}; "
                    f"known: all, {', '.join(FACTORS)}")
    if args.plant:  # plant file, map and their fit checked now, before any run folder (MJCF: mujoco, URDF: pybullet)
        check_plant_fit(args.plant, args.plant_map, args.backend, args.robot, p)
    if args.ray is not None:
        if importlib.util.find_spec("ray") is None:  # (not imported here: RayPool sets Ray up first)
            p.error("--ray needs Ray: pip install 'stepwise[ray]' (or pip install ray)")
        if args.ray != "__local_mode__":  # an address that does not answer: refused now, in seconds
            try:
                check_ray_address(args.ray)
            except RuntimeError as err:
                refuse(str(err))
    setup_logging()
    jobs = args.jobs or os.cpu_count() or 1
    pool = None
    if args.ray is not None:  # Ray set up (or its address refused, one line) before any folder is made
        pool = open_ray_pool(None if args.ray == "__local_mode__" else args.ray, jobs)
    # an existing sweep folder made with the same run options is resumed (its finished runs kept)
    try:
        out = open_batch(args, "sweep", run_options(args), extent=sweep_extent(args))
    except BaseException:
        if pool is not None:
            pool.close()
        raise
    specs = make_specs(args, out)
    clock = WallClock()
    records: list[dict] = []
    executor = f"ray-local:{jobs}" if args.ray == "__local_mode__" else f"ray:{args.ray}" if args.ray else f"local-pool:{jobs}"
    with RunGuard() as guard:
        guard.check()  # a signal since the folder was taken
        if pool is None:
            pool = LocalPool(jobs)
        # waiting on the runs: a signal stops the pool at once
        guard.running(f"running {len(specs)} runs ({executor}) -> {out}", defer=False)
        try:
            records = run_all(specs, pool, progress=not args.no_progress)
        except KeyboardInterrupt as exc:
            records = getattr(exc, "records", [])
            raise
        finally:
            pool.close()
    records = complete_records(specs, records, getattr(pool, "stopped_records", []))
    not_run = [r for r in records if r.get("status") == NOT_RUN]
    records = [r for r in records if r.get("status") != NOT_RUN]
    failed = [r for r in records if r.get("status") == "error"]
    status, message = guard.status if guard.status != "fell" else "completed", guard.message
    if status == "completed" and failed:
        status, message = "error", f"{len(failed)} of {len(specs)} runs failed: " + "; ".join(
            f"{os.path.basename(r['out'])}: {r.get('message')}" for r in failed[:2])
    wall = clock.elapsed()
    groups = report(records)
    series = TimeSeries()
    for r in records:
        e = worst_plateau_error(r)
        lab = r["labels"]
        key = f"{lab['controller']}|{lab['scenario']}" + ("" if lab["factor"] in ("all", "none") else f"|{lab['factor']}")
        series.add(**{f"falls_{key}": float(bool(r.get("fell")))})
        if e is not None and not r.get("fell"):
            series.add(**{f"err_{key}": e})
    sim_time = float(sum(r.get("sim_time_s") or 0.0 for r in records))
    counts = {"runs_planned": len(specs), "runs_done": len(records), "runs_failed": len(failed),
              "runs_not_run": len(not_run)}
    rep = {"executor": executor, "backend": args.backend, **counts, "status": status,
           **({"plant_draw": args.plant_draw} if args.plant_draw else {}),
           **({"message": message} if message else {}), "groups": groups,
           "not_run": [{"run": os.path.basename(r["out"]), "status": NOT_RUN, "replay": r["command"]} for r in not_run]}
    write_json(os.path.join(out, "report.json"), rep)
    summary = {
        "fell": any(bool(r.get("fell")) for r in records), "status": status,
        **({"message": message} if message else {}), **counts, "sim_time_s": sim_time,
        "wall_time_s": wall, "realtime_factor": sim_time / wall if wall > 0 else None,
        "ticks": int(sum(r.get("ticks") or 0 for r in records)),
        "qp_failures": int(sum(r.get("qp_failures") or 0 for r in records)),
        "executor": executor, "runs": len(records), "runs_per_hour": 3600 * len(records) / wall if wall > 0 else None,
        "report": os.path.join(out, "report.json"),
        **({"plant_draw": args.plant_draw} if args.plant_draw else {}),
    }
    finish(out, summary, series, plot)
    print_report(groups, summary)
    if args.plant_draw:
        print(f"plant seeds ({args.plant_draw['source']} draw seed {args.plant_draw['draw_seed']}): "
              f"{' '.join(map(str, args.plant_draw['plant_seeds']))}")
    return {**summary, "groups": groups}


def random_plants(args, argv: list[str] | None) -> dict | None:
    """``--random-plants N``: draw the plant seeds (set ``args.plant_seeds``) and return the
    draw's record (None without the option). The draw seed is ``--draw-seed``, else ``--seed``
    when given, else the clock. Raises ValueError (one line) for options that clash."""
    if args.draw_seed is not None and args.random_plants is None:
        raise ValueError("--draw-seed goes with --random-plants")
    if args.random_plants is None:
        return None
    given = [o for o in ("--plant-seeds", "--first-plant", "--plants") if _given(argv, o)]
    if given:
        raise ValueError(f"--random-plants draws the plant seeds: drop {', '.join(given)}")
    if args.each_factor:
        raise ValueError("--random-plants and --each-factor: choose one")
    source = "--draw-seed" if args.draw_seed is not None else "--seed" if _given(argv, "--seed") else "clock"
    draw_seed = args.draw_seed if args.draw_seed is not None else args.seed if source == "--seed" else clock_seed()
    args.plant_seeds = draw_plant_seeds(args.random_plants, draw_seed)
    return {"random_plants": args.random_plants, "draw_seed": int(draw_seed), "source": source,
            "range": list(RANDOM_PLANT_RANGE), "plant_seeds": list(args.plant_seeds)}


def _given(argv: list[str] | None, option: str) -> bool:
    """Whether ``option`` is on the command line (``--opt V`` or ``--opt=V``)."""
    return any(a == option or a.startswith(option + "=") for a in (sys.argv[1:] if argv is None else argv))


def run_options(args) -> dict:
    """The run-shaping options of this sweep (its manifest): a resume must repeat them."""
    def digest(path):
        return None if path is None else {"name": os.path.basename(path), "sha256": file_digest(path)}

    return {"robot": args.robot, "backend": args.backend, "duration": args.duration or None, "seed": args.seed,
            "scenarios": sorted(args.scenarios), "plateau": args.plateau, "factors": args.factors,
            "each_factor": args.each_factor, "plant_scale": args.plant_scale, "safeguards": args.safeguards,
            "plant_file": digest(args.plant), "plant_map": digest(args.plant_map), "code_version": code_version(),
            # a fresh draw is its own sweep: a resume must repeat the draw seed
            **({"plant_draw": {k: args.plant_draw[k] for k in ("random_plants", "draw_seed")}}
               if getattr(args, "plant_draw", None) else {})}


def sweep_extent(args) -> dict:
    """What this sweep covers and may grow by over resumes: plants and controllers."""
    seeds = list(args.plant_seeds) if args.plant_seeds else list(range(args.first_plant, args.first_plant + args.plants))
    return {"plant_seeds": seeds, "nominal": bool(args.nominal), "controllers": list(args.controllers)}


def complete_records(specs: list[RunSpec], records: list[dict], stopped: list[dict]) -> list[dict]:
    """One record per spec: those gathered, those a stopping pool returned, the folders written
    while the pool stopped, and ``not run`` for the rest."""
    by_out = {r["out"]: r for r in records}
    for r in stopped:
        by_out.setdefault(r["out"], r)
    out = []
    for spec in specs:
        rec = by_out.get(spec.out)
        if rec is None or rec.get("status") == NOT_RUN:
            done = read_summary(spec.out)
            rec = ({**done, "labels": dict(spec.labels), "out": spec.out, "command": spec.command()}
                   if done is not None else not_run_record(spec))
        out.append(rec)
    return out


def print_report(groups: list[dict], summary: dict | None = None) -> None:
    print(f"\n{'scenario':8s} {'factor':16s} {'controller':16s} {'runs':>4s} {'falls':>5s} {'errors':>6s} "
          f"{'fall 95% CI':>13s} {'start':>5s} {'median':>7s} {'p95':>7s} {'<=0.05':>6s} {'all ok':>6s}  worse than H-LIP on")
    for g in groups:
        ci = f"{g['fall_rate_ci95'][0]:.2f}-{g['fall_rate_ci95'][1]:.2f}"
        med = "--" if g["plateau_error_median"] is None else f"{g['plateau_error_median']:.3f}"
        p95 = "--" if g["plateau_error_p95"] is None else f"{g['plateau_error_p95']:.3f}"
        within = "--" if g["within_target_fraction"] is None else f"{g['within_target_fraction']:.2f}"
        errors = sum(f["status"] == "error" for f in g["failed_runs"])  # (interrupted runs are no errors)
        print(f"{g['scenario']:8s} {g['factor']:16s} {g['controller']:16s} {g['runs']:4d} {g['falls']:5d} "
              f"{errors:6d} {ci:>13s} {g.get('start_falls', 0):5d} {med:>7s} {p95:>7s} {within:>6s} "
              f"{g.get('within_target_runs', 0):6d}  "
              f"{', '.join(g['fell_where_hlip_did_not']) or '-'}")
        if g.get("fell_plant_seeds"):
            print(f"    fell on plant seeds: {' '.join(map(str, g['fell_plant_seeds']))}")
        for w in g["worst"][:2]:
            if w["fell"] or (w["worst_plateau_error"] or 0) > ERROR_TARGET:
                print(f"    worst {w['plant']}: {'fell at %.1f s' % w['sim_time_s'] if w['fell'] else 'error %.3f' % w['worst_plateau_error']}"
                      f"  replay: {w['replay']}")
    if summary is not None:
        line = (f"status {summary['status']}: {summary['runs_done']} of {summary['runs_planned']} runs done, "
                f"{summary['runs_failed']} failed, {summary['runs_not_run']} not run")
        print(line + (f" ({summary['message']})" if summary.get("message") else ""))


if __name__ == "__main__":
    sys.exit(exit_status(main()))
