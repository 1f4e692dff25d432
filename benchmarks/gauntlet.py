"""The gauntlet: every low-level change is run against the same scenarios, and its table is set
beside a committed baseline, flagging what got worse (issue #21).

    python benchmarks/gauntlet.py --quick --jobs 2 --out runs/gauntlet-quick     # about 10 min on 2 cores
    python benchmarks/gauntlet.py --jobs 2 --out runs/gauntlet                   # the full gauntlet (hours)
    python benchmarks/gauntlet.py --ray auto --out runs/gauntlet                 # on a Ray cluster
    python benchmarks/gauntlet.py --out runs/g --only e1 square --baseline old/report.json

Each run is a child process running an example script (harness.batch: ``examples/walk.py
--controller C --backend B ... --out DIR/runs/<name>``, ``examples/path.py`` for the square),
so the gauntlet is resumable: a run whose folder holds a finished summary.json is not run
again, and a gauntlet stopped part way continues where it stopped with the same ``--out``
(a folder made with another form or ``--duration``, or whose runs had other arguments, is
refused; ``--overwrite`` starts afresh). The scenarios (``--only`` picks some):

full (the gauntlet that accepts a change):
    e1          nominal E1, the preset's profile, three controllers, MuJoCo and PyBullet
    e5-fx50, e5-fx100, e5-fy25, e5-fy50
                drag 50 / 100 N forward, 25 / 50 N sideways ramped in over 5 s while stepping in
                place for 30 s: the runs of ``examples/experiment.py e5`` (harness.experiments),
                three controllers, MuJoCo; drift (m/s, steps 0-80 and 80-100) as e5 measures it
    push-fwd, push-side
                40 N for 0.2 s on the pelvis, forward / sideways, at t = 6.5 s while walking 0.5 m/s
    e6-down     E6's downhill walk (floor descending 0.1 rad, plateaus 0 / 0.5 / 1.0 m/s), three
                controllers, MuJoCo
    square      ``examples/path.py --path square``, three controllers, MuJoCo and PyBullet
                (cross-track RMS and max of the COM track)
    g1          the G1, ``--profile 0:0:4,0.4:0:8``, three controllers
    g1-e1       the G1's own E1 (its preset's profile, scaled to its size), three controllers
    go2         the Go2 trotting, ``--profile 0:0:4,0.5:0:8``, three controllers
    go2-e1      the Go2 trotting its own profile (0.5 m/s forward, 0.2 m/s sideways, 0.5 rad/s
                turning), three controllers, MuJoCo and PyBullet
    bolt        Bolt (point feet), ``--profile 0:0:4,0.2:0:8``, three controllers, MuJoCo and PyBullet
    bolt-e1     Bolt's own profile (in place, 0.2 m/s forward, 0.2 m/s sideways), three controllers,
                MuJoCo and PyBullet
    user-plant  the user plant of tests/test_user_plant.py (stepwise's Cassie renamed, written into
                DIR/user-plant/ by that test's own writer), E1, three controllers: the plumbing
    plants      randomized plants 0-19 (``--plant-seed N``, all factors), E1, MuJoCo, three controllers
                (run last, plant by plant)

quick (``--quick``, run before and after each low-level change):
    e1-short      nominal E1 on plateaus ``0:0:4,0.5:0:4,1.0:0:5,0:0.3:5``, three controllers, MuJoCo
    plants-short  randomized plants 0-3 on the same profile, adaptive-output
    e5-fx50       (as above) adaptive-state
    g1            (as above) adaptive-state
    go2           (as above) adaptive-state
    bolt          (as above) adaptive-state, MuJoCo
    square        (as above) adaptive-state, MuJoCo
    fresh-plants  8 plants drawn fresh for each new gauntlet folder (seeds in [10^4, 10^7), from the
                  clock or ``--fresh-seed S``; recorded in DIR/fresh-plants.json and reused on a
                  resume), the start of E1 (settle, launch, ``--profile 0:0:4``: 5.5 s), adaptive-state:
                  a check on plants no one has tuned on; compared with the baseline by falls only

A row is a scenario x controller x engine: runs, falls, the worst plateau error (largest
|component| over the plateaus and runs, m/s) and the medians over its runs of the quality
figures (harness.quality, t >= 3 s), drift for E5 and cross-track for the square. The figures
are over the runs that did not fall; a row whose runs all fell shows those runs' figures
(``quality_from: "fell"``) and is compared on its figures only with a baseline row of the same
kind. Rows are matched with the baseline by (scenario, controller, engine): scenarios that
differ between the quick and the full form have different names, so a full run against the
quick baseline compares the rows the two share (and says so).

A row is flagged when it fell more often than the baseline (falls / runs), or when a figure
exceeds ``1.2 x baseline + floor``, the floor by unit: 0.005 m for lengths, 0.5 deg for
angles, 0.01 for shares (torque saturation), 0.01 m/s for velocities (plateau error, drift),
0.05 for the touchdown-time ratios (the median is compared as its distance from 1, late and
early alike; the IQR as it is), 0.5 for counts (one new QP failure is flagged) and 0.05 per
1000 ticks. COM height mean is shown but not compared (the error against z0 is).

Output: the table on stdout (each row with its baseline row under it, ``!`` after a flagged
figure, then the flags in words), ``DIR/report.json`` (``scenarios``: one entry per row with
``scenario``, ``controller``, ``engine``, ``runs``, ``falls``, ``worst_error``,
``quality_median``, the extra figures, ``flags`` and the baseline row) and ``DIR/report.md``.
Exit status 0 when every run finished (regressions included: they are printed), 1 when runs
errored, 130 when stopped (the report then covers what finished), 2 for a bad command line.
``--report-only`` runs nothing and reports the runs already finished in ``--out`` (e.g.
against another ``--baseline``). ``--duration S`` (for tests) caps every run at S simulated seconds: a smoke test of the
plumbing whose figures are not comparable to a baseline (run folders get a ``-dS`` suffix).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # the runs are the parallelism
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import importlib.util  # noqa: E402
import json  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Iterable  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

from harness.batch import LocalPool, RayPool, RunSpec, run_all  # noqa: E402

try:  # batch folders with a manifest (harness.batch of 2026-12-17 on; older checkouts: no manifest)
    from harness.batch import code_version, open_batch  # noqa: E402
except ImportError:  # (a baseline taken from a worktree of an older commit)
    code_version = open_batch = None
from harness.cli import CONTROLLERS  # noqa: E402
from harness.experiments import experiment_runs, run_metrics  # noqa: E402
from harness.quality import BY_JOINT_KEY, QUALITY_KEYS, quality_median  # noqa: E402
from harness.results import FINAL_STATUSES, read_summary, write_json  # noqa: E402
from harness.sweeps import worst_plateau_error  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def examples_folder() -> str:
    """The examples of the checkout whose packages are imported (a worktree on PYTHONPATH runs
    its own scripts), else those beside this script."""
    spec = importlib.util.find_spec("harness")
    if spec is not None and spec.origin:
        beside = os.path.join(os.path.dirname(os.path.dirname(spec.origin)), "examples")
        if os.path.isfile(os.path.join(beside, "walk.py")):
            return beside
    return os.path.join(REPO, "examples")


EXAMPLES = examples_folder()
BASELINE = os.path.join(REPO, "docs", "results", "gauntlet-baseline.json")
BASELINE_FULL = os.path.join(REPO, "docs", "results", "gauntlet-baseline-full.json")
ENGINES = ("mujoco", "pybullet")
SHORT_E1 = "0:0:4,0.5:0:4,1.0:0:5,0:0.3:5"  # the quick form's E1 plateaus
G1_PROFILE = "0:0:4,0.4:0:8"
GO2_PROFILE = "0:0:4,0.5:0:8"
BOLT_PROFILE = "0:0:4,0.2:0:8"
PUSH_AT = 6.5  # s since the start: 5 s into walking at 0.5 m/s (settling and launch take 1.5 s)
FULL_PLANTS = tuple(range(20))
QUICK_PLANTS = tuple(range(4))
FRESH_PLANTS = 8  # plants of the quick form's fresh-plants row
FRESH_START = "0:0:4"  # its profile: the start of E1 (settle 0.5 s, launch 1 s, 4 s in place)
FRESH_FILE = "fresh-plants.json"  # DIR/...: the row's draw (seeds reused when the gauntlet resumes)
#: a figure is worse than the baseline above RATIO x baseline + its floor
RATIO = 1.2
#: exit statuses
EXIT_ERRORS, EXIT_USAGE, EXIT_STOPPED = 1, 2, 130


# ---------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class Scenario:
    """One scenario: an example's arguments run for each controller, engine and variant.

    Attributes:
        name: the scenario's key (rows are matched with the baseline by it).
        description: one line for the printout.
        example: ``walk`` or ``path`` (``examples/<example>.py``).
        argv: the example's arguments besides ``--controller``, ``--backend`` and ``--out``.
        controllers, engines: the rows of the scenario.
        variants: (tag, extra arguments) of the runs of each row (default one run).
        kind: ``walk``, ``e5`` (drift measured) or ``path`` (cross-track measured).
    """

    name: str
    description: str
    example: str
    argv: tuple[str, ...]
    controllers: tuple[str, ...] = CONTROLLERS
    engines: tuple[str, ...] = ("mujoco",)
    variants: tuple[tuple[str, tuple[str, ...]], ...] = (("", ()),)
    kind: str = "walk"


def plant_variants(seeds: Iterable[int]) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """One run per randomized plant (all factors, moderate ranges)."""
    return tuple((f"plant{s}", ("--plant-seed", str(s))) for s in seeds)


def e5_args(axis: str, force: float) -> tuple[str, ...]:
    """walk.py arguments of the E5 run of ``experiment.py e5`` with this drag (axis ``x`` or ``y``)."""
    label = f"F{axis}{force:g}"
    run = next(r for r in experiment_runs("e5", ("hlip",), [float(force)], []) if r.label.endswith(label))
    return tuple(run.args)


def e5_scenario(axis: str, force: float, controllers: tuple[str, ...]) -> Scenario:
    where = "forward" if axis == "x" else "sideways"
    return Scenario(f"e5-f{axis}{force:g}", f"E5 drag {force:g} N {where}, stepping in place 30 s", "walk",
                    e5_args(axis, force), controllers, kind="e5")


def push_scenario(name: str, fx: float, fy: float) -> Scenario:
    where = "forward" if fx else "sideways"
    return Scenario(name, f"40 N 0.2 s pelvis push {where} at {PUSH_AT:g} s, walking 0.5 m/s", "walk",
                    ("--profile", "0.5:0:10", "--push", f"{fx:g}:{fy:g}:{PUSH_AT:g}:0.2"))


def full_scenarios(user_plant: tuple[str, str]) -> list[Scenario]:
    """The full gauntlet (``user_plant``: the plant file and map of the user-plant scenario)."""
    xml, toml = user_plant
    return [
        Scenario("e1", "nominal E1 (the preset's profile)", "walk", (), engines=ENGINES),
        e5_scenario("x", 50, CONTROLLERS), e5_scenario("x", 100, CONTROLLERS),
        e5_scenario("y", 25, CONTROLLERS), e5_scenario("y", 50, CONTROLLERS),
        push_scenario("push-fwd", 40, 0), push_scenario("push-side", 0, 40),
        # E6 downhill: with the low level of 531b451 every controller falls 1.6 s into the ramp to 1 m/s
        # (the paper report of 2026-12-17, docs/results/paper); on 2026-12-12 none did
        Scenario("e6-down", "E6: floor descending 0.1 rad, 0 / 0.5 / 1.0 m/s forward", "walk",
                 ("--slope", "0.1", "--profile", "0:0:10,0.5:0:10,1.0:0:10")),
        Scenario("square", "path.py --path square", "path", ("--path", "square"), engines=ENGINES, kind="path"),
        Scenario("g1", f"G1, --profile {G1_PROFILE}", "walk", ("--robot", "g1", "--profile", G1_PROFILE)),
        Scenario("g1-e1", "G1, its own E1 (preset profile)", "walk", ("--robot", "g1")),
        Scenario("go2", f"Go2 trot, --profile {GO2_PROFILE}", "walk", ("--robot", "go2", "--profile", GO2_PROFILE)),
        Scenario("go2-e1", "Go2 trot, its own profile (forward, sideways, turning)", "walk", ("--robot", "go2"),
                 engines=ENGINES),
        Scenario("bolt", f"Bolt, --profile {BOLT_PROFILE}", "walk", ("--robot", "bolt", "--profile", BOLT_PROFILE),
                 engines=ENGINES),
        Scenario("bolt-e1", "Bolt, its own profile (in place, forward, sideways)", "walk", ("--robot", "bolt"),
                 engines=ENGINES),
        Scenario("user-plant", "user plant of tests/test_user_plant.py, E1", "walk",
                 ("--plant", xml, "--plant-map", toml)),
        # last: the longest scenario (a full gauntlet stopped part way has every other kind)
        Scenario("plants", f"randomized plants {FULL_PLANTS[0]}-{FULL_PLANTS[-1]} (all factors), E1", "walk", (),
                 variants=plant_variants(FULL_PLANTS)),
    ]


def fresh_scenario(seeds: Iterable[int]) -> Scenario:
    """The quick form's fresh-plants row: the start of E1 on freshly drawn plants."""
    seeds = tuple(seeds)
    return Scenario("fresh-plants", f"{len(seeds)} fresh plants (seeds drawn for this gauntlet), start of E1 "
                    f"({FRESH_START})", "walk", ("--profile", FRESH_START), ("adaptive-state",),
                    variants=plant_variants(seeds), kind="fresh")


def quick_scenarios(fresh_seeds: Iterable[int] = ()) -> list[Scenario]:
    """The quick gauntlet (fits in 10 minutes on 2 cores); ``fresh_seeds``: the plants of its
    fresh-plants row (:func:`fresh_draw`)."""
    return [
        Scenario("e1-short", f"nominal E1 on short plateaus {SHORT_E1}", "walk", ("--profile", SHORT_E1)),
        Scenario("plants-short", f"randomized plants {QUICK_PLANTS[0]}-{QUICK_PLANTS[-1]}, E1 on {SHORT_E1}", "walk",
                 ("--profile", SHORT_E1), ("adaptive-output",), variants=plant_variants(QUICK_PLANTS)),
        e5_scenario("x", 50, ("adaptive-state",)),
        Scenario("g1", f"G1, --profile {G1_PROFILE}", "walk", ("--robot", "g1", "--profile", G1_PROFILE),
                 ("adaptive-state",)),
        Scenario("go2", f"Go2 trot, --profile {GO2_PROFILE}", "walk", ("--robot", "go2", "--profile", GO2_PROFILE),
                 ("adaptive-state",)),
        Scenario("bolt", f"Bolt, --profile {BOLT_PROFILE}", "walk", ("--robot", "bolt", "--profile", BOLT_PROFILE),
                 ("adaptive-state",)),
        Scenario("square", "path.py --path square", "path", ("--path", "square"), ("adaptive-state",), kind="path"),
        fresh_scenario(fresh_seeds),
    ]


def scenario_names(quick: bool) -> list[str]:
    """The scenario keys of the quick or the full form."""
    return [s.name for s in (quick_scenarios() if quick else full_scenarios(("", "")))]


def fresh_draw(out: str, draw_seed: int | None = None) -> dict:
    """The fresh-plants row's draw of the gauntlet folder ``out``: the one recorded in
    ``out/fresh-plants.json`` (a resume), else a new one (``draw_seed``, else the clock),
    written there. Returns ``{"draw_seed", "source", "plant_seeds", "range"}``."""
    from harness.sweeps import RANDOM_PLANT_RANGE, clock_seed, draw_plant_seeds

    path = os.path.join(out, FRESH_FILE)
    if os.path.isfile(path):
        with open(path) as fh:
            old = json.load(fh)
        if draw_seed is None or draw_seed == old.get("draw_seed"):
            return old
        usage_error(f"--fresh-seed {draw_seed}: {out} holds the draw of seed {old.get('draw_seed')}; "
                    "use another --out or --overwrite")
    source = "clock" if draw_seed is None else "--fresh-seed"
    draw_seed = clock_seed() if draw_seed is None else draw_seed
    draw = {"draw_seed": int(draw_seed), "source": source, "range": list(RANDOM_PLANT_RANGE),
            "plant_seeds": draw_plant_seeds(FRESH_PLANTS, draw_seed)}
    os.makedirs(out, exist_ok=True)
    write_json(path, draw)
    return draw


def run_name(scenario: Scenario, tag: str, controller: str, engine: str, duration: float | None) -> str:
    """The folder name of one run under DIR/runs/."""
    parts = [scenario.name, *([tag] if tag else []), controller, engine]
    return "-".join(parts) + (f"-d{duration:g}" if duration else "")


def make_specs(scenarios: list[Scenario], out: str, duration: float | None) -> list[RunSpec]:
    """The run list of the scenarios, each run into ``out/runs/<name>``."""
    specs = []
    for sc in scenarios:  # plant by plant: a partial run compares the controllers on the same plants
        for tag, extra in sc.variants:
            for engine in sc.engines:
                for controller in sc.controllers:
                    argv = ("--controller", controller, "--backend", engine, *sc.argv, *extra,
                            *(("--duration", f"{duration:g}") if duration else ()))
                    name = run_name(sc, tag, controller, engine, duration)
                    specs.append(RunSpec(sc.example, argv, os.path.join(out, "runs", name),
                                         labels={"scenario": sc.name, "controller": controller, "engine": engine,
                                                 "variant": tag, "run": name, "kind": sc.kind},
                                         script=os.path.join(EXAMPLES, f"{sc.example}.py")))
    return specs


def write_user_plant_files(folder: str) -> tuple[str, str]:
    """The user plant of tests/test_user_plant.py written into ``folder`` by the writer that test
    uses (:func:`robots.user_plant.write_user_plant`: the same MJCF and map TOML); (xml, toml)."""
    xml, toml = os.path.join(folder, "user_cassie.xml"), os.path.join(folder, "user_cassie.toml")
    if os.path.isfile(xml) and os.path.isfile(toml):
        return xml, toml
    import robots
    from robots.user_plant import write_user_plant

    os.makedirs(folder, exist_ok=True)
    return write_user_plant(robots.load("cassie"), folder)


def stale_runs(specs: list[RunSpec]) -> list[str]:
    """Run folders holding a summary of other arguments than their spec's (a resumed gauntlet
    must not mix them)."""
    bad = []
    for s in specs:
        summary = read_summary(s.out)
        if summary is None or "argv" not in summary:
            continue
        argv, rest = [], list(summary["argv"])
        while rest:
            a = rest.pop(0)
            if a == "--out":
                rest.pop(0) if rest else None
            elif a != "--overwrite":
                argv.append(a)
        if argv != list(s.argv):
            bad.append(s.out)
    return bad


# ---------------------------------------------------------------- the report
def run_extras(record: dict) -> dict:
    """The figures a run's kind adds: E5 drift from its timeseries (as experiment.py e5), path cross-track."""
    kind = record["labels"].get("kind")
    if kind == "e5":
        path = os.path.join(record["out"], "timeseries.npz")
        z = dict(np.load(path)) if os.path.isfile(path) else {}
        return {"drift_m_per_s": run_metrics(z).get("drift_m_per_s", {})}
    if kind == "path":
        return {k: record.get(k) for k in ("cross_track_rms_m", "cross_track_max_m", "finished")}
    return {}


def _median(values: list) -> float | None:
    values = [float(v) for v in values if v is not None]
    return float(np.median(values)) if values else None


def group_row(key: tuple[str, str, str], records: list[dict], description: str = "") -> dict:
    """The report entry of one (scenario, controller, engine) from its runs' records."""
    scenario, controller, engine = key
    valid = [r for r in records if r.get("status") in FINAL_STATUSES]
    fell = [r for r in valid if r.get("fell")]
    standing = [r for r in valid if not r.get("fell")]
    pool, source = (standing, "completed") if standing else (fell, "fell") if fell else ([], None)
    extras = [run_extras(r) for r in pool]
    row = {
        "scenario": scenario, "controller": controller, "engine": engine, "description": description,
        "runs": len(valid), "falls": len(fell), "errors": sum(r.get("status") == "error" for r in records),
        "worst_error": max((e for e in (worst_plateau_error(r) for r in pool) if e is not None), default=None),
        "quality_median": quality_median([r.get("quality") for r in pool]), "quality_from": source,
        "fell_runs": [{"run": r["labels"]["run"], "sim_time_s": r.get("sim_time_s")} for r in fell],
        "failed_runs": [{"run": r["labels"]["run"], "status": r.get("status"), "message": r.get("message"),
                         "replay": r.get("command")} for r in records if r not in valid],
        "wall_time_s": float(sum(r.get("wall_time_s") or 0.0 for r in records)),
    }
    kind = records[0]["labels"].get("kind") if records else None
    if kind == "fresh":  # the plants of the row (fresh for each gauntlet) and those that fell
        row["kind"] = kind
        row["plant_seeds"] = sorted(int(r["labels"]["variant"][5:]) for r in records)
        row["fell_plant_seeds"] = sorted(int(r["labels"]["variant"][5:]) for r in fell)
    if kind == "e5":
        spans = sorted({k for e in extras for k in e["drift_m_per_s"]})
        row["drift_m_per_s"] = {k: _median([e["drift_m_per_s"].get(k) for e in extras]) for k in spans}
    if kind == "path":
        row["cross_track_rms_m"] = _median([e["cross_track_rms_m"] for e in extras])
        row["cross_track_max_m"] = _median([e["cross_track_max_m"] for e in extras])
        row["finished"] = sum(bool(e["finished"]) for e in extras)
    return row


def build_rows(records: list[dict], scenarios: list[Scenario]) -> list[dict]:
    """Rows in scenario order, then engine, then controller (CONTROLLERS order)."""
    described = {s.name: s.description for s in scenarios}
    order = {s.name: i for i, s in enumerate(scenarios)}
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for r in records:
        lab = r["labels"]
        groups.setdefault((lab["scenario"], lab["controller"], lab["engine"]), []).append(r)
    keys = sorted(groups, key=lambda k: (order.get(k[0], 99), k[0], ENGINES.index(k[2]) if k[2] in ENGINES else 9,
                                         CONTROLLERS.index(k[1]) if k[1] in CONTROLLERS else 9))
    return [group_row(k, groups[k], described.get(k[0], "")) for k in keys]


# ---------------------------------------------------------------- comparison with a baseline
def floor_of(metric: str) -> float:
    """The absolute floor of a figure's regression threshold (module docstring)."""
    if metric in ("touchdown_ratio_median", "touchdown_ratio_iqr"):
        return 0.05
    if metric == "qp_failures_per_1000_ticks":
        return 0.05
    if metric == "qp_failures":
        return 0.5
    if metric == "worst_error" or metric.startswith("drift") or metric.endswith("_m_per_s"):
        return 0.01
    if metric.endswith("_deg"):
        return 0.5
    if metric.endswith("_share"):
        return 0.01
    if metric.endswith("_m"):
        return 0.005
    raise ValueError(f"no floor for {metric!r}")


def badness(metric: str, value: float) -> float:
    """The figure as compared (larger is worse): the touchdown ratio median as |ratio - 1|."""
    return abs(value - 1.0) if metric == "touchdown_ratio_median" else abs(value)


#: quality figures compared (the COM height mean is a level, its error against z0 is compared; the
#: per-motor saturation table is summed up by its largest share)
COMPARED_QUALITY = tuple(k for k in QUALITY_KEYS if k not in ("com_height_mean_m", BY_JOINT_KEY))


def row_figures(row: dict) -> dict[str, float | None]:
    """The comparable figures of a row, flat: worst_error, the quality keys, drift_<span>, cross-track."""
    out: dict[str, float | None] = {"worst_error": row.get("worst_error")}
    q = row.get("quality_median") or {}
    out.update({k: q.get(k) for k in COMPARED_QUALITY})
    for span, v in (row.get("drift_m_per_s") or {}).items():
        out[f"drift_{span}_m_per_s"] = v
    for k in ("cross_track_rms_m", "cross_track_max_m"):
        if k in row:
            out[k] = row[k]
    return out


def compare_row(row: dict, base: dict | None) -> list[dict]:
    """What got worse in ``row`` against its baseline row: a fall rate above the baseline's, or a
    figure above RATIO x baseline + floor (figures compared only between rows of the same
    ``quality_from``)."""
    if base is None or not row.get("runs"):
        return []
    flags = []
    rate, base_rate = row["falls"] / row["runs"], (base["falls"] / base["runs"] if base.get("runs") else 0.0)
    if rate > base_rate:
        flags.append({"what": "falls", "value": f"{row['falls']}/{row['runs']}",
                      "baseline": f"{base['falls']}/{base.get('runs', 0)}"})
    if row.get("quality_from") != base.get("quality_from") or row.get("kind") == "fresh":
        return flags  # (fresh plants differ from the baseline's: their figures are not comparable)
    now, then = row_figures(row), row_figures(base)
    for metric, value in now.items():
        b = then.get(metric)
        if value is None or b is None:
            continue
        limit = RATIO * badness(metric, b) + floor_of(metric)
        if badness(metric, value) > limit:
            flags.append({"what": metric, "value": value, "baseline": b, "limit": limit})
    return flags


def row_key(row: dict) -> tuple[str, str, str]:
    return row["scenario"], row["controller"], row["engine"]


def attach_baseline(rows: list[dict], baseline: dict | None) -> int:
    """Set each row's ``baseline`` (the baseline's row of the same key, or None) and ``flags``;
    return the number of rows matched."""
    by_key = {row_key(b): b for b in (baseline or {}).get("scenarios", [])}
    matched = 0
    for row in rows:
        base = by_key.get(row_key(row))
        matched += base is not None
        row["baseline"] = None if base is None else {k: v for k, v in base.items() if k not in ("baseline", "flags")}
        row["flags"] = compare_row(row, base)
    return matched


def flag_text(row: dict, flag: dict) -> str:
    """One line naming a regression."""
    where = f"{row['scenario']} / {row['controller']} / {row['engine']}"
    if flag["what"] == "falls":
        return f"{where}: falls {flag['baseline']} -> {flag['value']}"
    return f"{where}: {flag['what']} {flag['baseline']:.4g} -> {flag['value']:.4g} (limit {flag['limit']:.4g})"


# ---------------------------------------------------------------- the table
def _q(key: str, scale: float = 1.0):
    def get(row: dict) -> float | None:
        v = (row.get("quality_median") or {}).get(key)
        return None if v is None else v * scale
    return get


def _extra(row: dict) -> str:
    """Drift (E5, steps 0-80) or cross-track RMS/max (paths), else empty."""
    if row.get("drift_m_per_s") is not None:
        d = row["drift_m_per_s"]
        v = d.get("steps_0_80")
        return "drift " + ("--" if v is None else f"{v:.3f}")
    if "cross_track_rms_m" in row:
        r, m = row.get("cross_track_rms_m"), row.get("cross_track_max_m")
        return "xt " + ("--" if r is None else f"{r:.3f}") + "/" + ("--" if m is None else f"{m:.3f}")
    return ""


#: (header, getter, format, the compared figure it shows)
COLUMNS = (
    ("err m/s", lambda r: r.get("worst_error"), "{:.3f}", "worst_error"),
    ("zrms cm", _q("com_height_error_rms_m", 100), "{:.1f}", "com_height_error_rms_m"),
    ("zmax cm", _q("com_height_error_max_m", 100), "{:.1f}", "com_height_error_max_m"),
    ("zstd cm", _q("com_height_std_m", 100), "{:.1f}", "com_height_std_m"),
    ("roll", _q("pelvis_roll_max_deg"), "{:.1f}", "pelvis_roll_max_deg"),
    ("pitch", _q("pelvis_pitch_max_deg"), "{:.1f}", "pelvis_pitch_max_deg"),
    ("land cm", _q("landing_error_median_m", 100), "{:.1f}", "landing_error_median_m"),
    ("td/T", _q("touchdown_ratio_median"), "{:.2f}", "touchdown_ratio_median"),
    ("sat %", _q("torque_saturation_share", 100), "{:.1f}", "torque_saturation_share"),
    ("slip cm", _q("stance_slip_p95_m", 100), "{:.1f}", "stance_slip_p95_m"),
    ("qpf", _q("qp_failures"), "{:.0f}", "qp_failures"),
)
HEAD = ("scenario", "controller", "engine", "runs", "falls")


def _cells(row: dict, flagged: set[str]) -> list[str]:
    """The table cells of a row (``!`` after a flagged figure)."""
    cells = [row["scenario"], row["controller"], row["engine"], str(row.get("runs", "")),
             str(row.get("falls", "")) + ("!" if "falls" in flagged else "")]
    for _, get, fmt, metric in COLUMNS:
        v = get(row)
        cells.append(("--" if v is None else fmt.format(v)) + ("!" if metric in flagged else ""))
    extra = _extra(row)
    extra_flagged = any(f.startswith(("drift", "cross_track")) for f in flagged)
    cells.append(extra + ("!" if extra_flagged else "") + (" (fell)" if row.get("quality_from") == "fell" else ""))
    return cells


def table_lines(rows: list[dict], markdown: bool = False) -> list[str]:
    """The table: each row, then its baseline row (``base``) when there is one."""
    headers = [*HEAD, *(c[0] for c in COLUMNS), "drift m/s; xtrack rms/max m"]
    lines_cells = []
    for row in rows:
        lines_cells.append(_cells(row, {f["what"] for f in row.get("flags") or []}))
        if row.get("baseline"):
            base = _cells(row["baseline"], set())
            lines_cells.append(["", "  base", "", *base[3:]])
    if markdown:
        out = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
        return out + ["| " + " | ".join(c) + " |" for c in lines_cells]
    widths = [max(len(h), *(len(c[i]) for c in lines_cells)) if lines_cells else len(h) for i, h in enumerate(headers)]
    fmt = lambda cs: "  ".join(c.ljust(w) if i < 3 or i == len(cs) - 1 else c.rjust(w)  # noqa: E731
                               for i, (c, w) in enumerate(zip(cs, widths)))
    return [fmt(headers), *(fmt(c) for c in lines_cells)]


def flag_lines(rows: list[dict]) -> list[str]:
    return [flag_text(row, f) for row in rows for f in row.get("flags") or []]


def markdown_report(report: dict) -> str:
    """DIR/report.md: what ran, the table, the flags."""
    base = report.get("baseline") or {}
    lines = [f"# Gauntlet ({'quick' if report['quick'] else 'full'})", "",
             f"Code under test: commit `{report['commit']}`{' (modified)' if report.get('dirty') else ''}, "
             f"{report['date']}; {report['runs_done']} of {report['runs_planned']} runs, "
             f"{report['wall_time_s'] / 60:.1f} min wall in this invocation.", ""]
    if base:
        lines += [f"Baseline: `{base.get('path')}` ({'quick' if base.get('quick') else 'full'}, commit "
                  f"`{base.get('commit')}`, {base.get('date')}); {base.get('rows_matched')} rows matched.", ""]
    if report.get("note"):
        lines += [report["note"], ""]
    fresh = report.get("fresh_plants")
    if fresh:
        lines += [f"Fresh plants (draw seed {fresh['draw_seed']}, {fresh['source']}): "
                  f"{' '.join(map(str, fresh['plant_seeds']))}.", ""]
    lines += ["Lengths in cm, angles in deg (max |roll|, |pitch|), `td/T` touchdown time / T, `sat` torque "
              "saturation share, `slip` stance slip p95, `qpf` QP failures; medians over the runs that did not "
              "fall; `!`: worse than the baseline.", ""]
    lines += table_lines(report["scenarios"], markdown=True)
    flags = flag_lines(report["scenarios"])
    lines += ["", "## Worse than the baseline", ""] + ([f"- {f}" for f in flags] if flags else ["none"])
    errors = [f"- {r['scenario']} / {fr['run']}: {fr['status']} {fr.get('message') or ''}"
              for r in report["scenarios"] for fr in r.get("failed_runs") or []]
    if errors:
        lines += ["", "## Runs that errored", "", *errors]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- provenance and the command line
def code_commit() -> tuple[str | None, list[str]]:
    """The commit of the stepwise packages imported (the worktree on PYTHONPATH, or the
    editable install) and its modified package files."""
    spec = importlib.util.find_spec("wbc")
    root = os.path.dirname(os.path.dirname(spec.origin)) if spec and spec.origin else REPO
    try:
        commit = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--", "robots", "planners", "wbc",
                                "backends", "harness", "examples"], capture_output=True, text=True).stdout.split("\n")
    except (OSError, subprocess.CalledProcessError):
        return None, []
    return commit, [d[3:] for d in dirty if d.strip()]


def load_baseline(path: str) -> dict:
    with open(path) as fh:
        return json.load(fh)


def default_baseline(quick: bool) -> str:
    """The full baseline for a full run when it is committed, else the quick one."""
    return BASELINE_FULL if not quick and os.path.isfile(BASELINE_FULL) else BASELINE


def usage_error(message: str) -> None:
    sys.stderr.write(f"benchmarks/gauntlet.py: error: {message}\n")
    raise SystemExit(EXIT_USAGE)


class Parser(argparse.ArgumentParser):
    def error(self, message: str):  # type: ignore[override]
        usage_error(f"{message} (--help: usage)")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = Parser(prog="benchmarks/gauntlet.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="the quick form (about 10 min on 2 cores)")
    p.add_argument("--jobs", type=int, default=None, help="local runs at a time (default: CPU count)")
    p.add_argument("--ray", nargs="?", const="__local__", default=None, metavar="ADDRESS",
                   help="run on Ray: no ADDRESS = a Ray instance on this machine with --jobs CPUs, else a cluster")
    p.add_argument("--out", required=True, help="gauntlet folder (runs in DIR/runs/, resumed when it exists)")
    p.add_argument("--baseline", default=None, metavar="FILE",
                   help="baseline report (default docs/results/gauntlet-baseline.json; a full run uses "
                        "gauntlet-baseline-full.json when committed)")
    p.add_argument("--only", nargs="+", default=None, metavar="SCENARIO", help="run only these scenarios")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="(tests) cap each run at S simulated seconds: a smoke run, not comparable to a baseline")
    p.add_argument("--fresh-seed", type=int, default=None, metavar="S",
                   help="(quick) draw seed of the fresh-plants row (default: the clock; a resume reuses the folder's)")
    p.add_argument("--report-only", action="store_true",
                   help="run nothing: the report of the runs already finished in --out (against --baseline)")
    p.add_argument("--overwrite", action="store_true", help="empty --out and start afresh (default: resume it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    args.example = "gauntlet"  # (the batch folder's kind and default name)
    names = scenario_names(args.quick)
    if args.only:
        unknown = [n for n in args.only if n not in names]
        if unknown:
            usage_error(f"--only: unknown scenario(s) {', '.join(unknown)} for the {'quick' if args.quick else 'full'}"
                        f" gauntlet; choose from {', '.join(names)}")
    if args.fresh_seed is not None and not (args.quick and 0 <= args.fresh_seed < 2**32):
        usage_error(f"--fresh-seed goes with --quick and must be in [0, 2^32), got {args.fresh_seed}")
    if args.jobs is not None and args.jobs < 1:
        usage_error(f"--jobs must be >= 1, got {args.jobs}")
    if args.duration is not None and not 2.0 <= args.duration <= 1000.0:
        usage_error(f"--duration must be within [2, 1000] s (settling and launch take 1.5 s), got {args.duration:g}")
    if args.baseline is not None and not os.path.isfile(args.baseline):
        usage_error(f"--baseline {args.baseline!r}: no such file")
    if args.ray is not None and importlib.util.find_spec("ray") is None:
        usage_error("--ray needs Ray: pip install 'stepwise[ray]' (or pip install ray)")
    return args


def selected_scenarios(args: argparse.Namespace, out: str) -> list[Scenario]:
    if args.quick:
        wanted = args.only or scenario_names(True)
        if "fresh-plants" in wanted:
            if args.report_only and not os.path.isfile(os.path.join(out, FRESH_FILE)):
                usage_error(f"--report-only: {out} holds no {FRESH_FILE} (the fresh-plants row's draw)")
            args.fresh = fresh_draw(out, args.fresh_seed)
            print(f"fresh plants (draw seed {args.fresh['draw_seed']}, {args.fresh['source']}): "
                  f"{' '.join(map(str, args.fresh['plant_seeds']))}")
        scenarios = quick_scenarios(getattr(args, "fresh", {}).get("plant_seeds", ()))
    else:
        wanted = args.only or scenario_names(False)
        user = write_user_plant_files(os.path.join(out, "user-plant")) if "user-plant" in wanted else ("", "")
        scenarios = full_scenarios(user)
    return [s for s in scenarios if not args.only or s.name in args.only]


def print_scenarios(scenarios: list[Scenario], specs: list[RunSpec], quick: bool) -> None:
    form = "quick" if quick else "full"
    print(f"gauntlet ({form}): {len(specs)} runs in {len(scenarios)} scenarios")
    for s in scenarios:
        n = len(s.engines) * len(s.controllers) * len(s.variants)
        print(f"  {s.name:13s} {n:3d} runs  {s.description}; {', '.join(s.controllers)} on {', '.join(s.engines)}")
    sys.stdout.flush()


def run_records(specs: list[RunSpec], args: argparse.Namespace) -> tuple[list[dict], bool]:
    """Run (resuming) the specs; (records, stopped)."""
    jobs = args.jobs or os.cpu_count() or 1
    pool = RayPool(None if args.ray == "__local__" else args.ray, jobs) if args.ray else LocalPool(jobs)
    previous = signal.signal(signal.SIGTERM, signal.default_int_handler)  # SIGTERM stops the pool as SIGINT does
    try:
        return run_all(specs, pool, progress=not args.no_progress), False
    except KeyboardInterrupt as exc:
        records = list(getattr(exc, "records", []))
        seen = {r["out"] for r in records}
        for s in specs:  # runs that wrote their folders while the pool stopped
            done = read_summary(s.out) if s.out not in seen else None
            if done is not None and done.get("status") in FINAL_STATUSES:
                records.append({**done, "labels": dict(s.labels), "out": s.out, "command": s.command()})
        return records, True
    finally:
        signal.signal(signal.SIGTERM, previous)
        pool.close()


def finished_records(specs: list[RunSpec]) -> list[dict]:
    """The records of the runs already finished (``--report-only``)."""
    records = []
    for s in specs:
        done = read_summary(s.out)
        if done is not None and done.get("status") in FINAL_STATUSES:
            records.append({**done, "labels": dict(s.labels), "out": s.out, "command": s.command()})
    return records


def make_report(args: argparse.Namespace, records: list[dict], scenarios: list[Scenario], specs: list[RunSpec],
                wall: float, stopped: bool) -> dict:
    """The report of the records against the baseline (``args.baseline`` or the default)."""
    rows = build_rows(records, scenarios)
    base_path = args.baseline or default_baseline(args.quick)
    baseline = load_baseline(base_path) if os.path.isfile(base_path) else None
    matched = attach_baseline(rows, baseline)
    commit, dirty = code_commit()
    notes = []
    if baseline is None:
        notes.append(f"no baseline ({base_path} not found): nothing compared")
    elif bool(baseline.get("quick")) != args.quick:
        notes.append(f"the baseline is the {'quick' if baseline.get('quick') else 'full'} gauntlet and this run the "
                     f"{'quick' if args.quick else 'full'} one: only the {matched} rows the two forms share are compared")
    if args.duration:
        notes.append(f"--duration {args.duration:g}: every run cut short, the comparison is not meaningful")
    done = sum(r.get("status") in FINAL_STATUSES for r in records)
    if stopped or done < len(specs):
        notes.append(f"{done} of {len(specs)} runs finished: the report covers those")
    return {
        "quick": args.quick, "commit": commit, "dirty": dirty,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "duration": args.duration, "scenarios_run": [s.name for s in scenarios],
        "runs_planned": len(specs), "runs_done": sum(r.get("status") in FINAL_STATUSES for r in records),
        "runs_errored": sum(r.get("status") == "error" for r in records),
        "wall_time_s": wall, "runs_wall_time_s": float(sum(r.get("wall_time_s") or 0.0 for r in records)),
        "status": "interrupted" if stopped else "completed" if done == len(specs) else "partial",
        "baseline": None if baseline is None else {"path": os.path.relpath(base_path, REPO) if base_path.startswith(REPO)
                                                   else base_path, "quick": bool(baseline.get("quick")),
                                                   "commit": baseline.get("commit"), "date": baseline.get("date"),
                                                   "rows_matched": matched},
        "note": "; ".join(notes), "scenarios": rows,
        **({"fresh_plants": args.fresh} if getattr(args, "fresh", None) else {}),
    }


def print_report(report: dict) -> None:
    base = report.get("baseline")
    print(f"\ngauntlet ({'quick' if report['quick'] else 'full'}) of commit {report['commit']}"
          f"{' (modified: ' + ', '.join(report['dirty']) + ')' if report.get('dirty') else ''}: "
          f"{report['runs_done']} of {report['runs_planned']} runs, {report['wall_time_s'] / 60:.1f} min wall")
    if base:
        print(f"baseline {base['path']}: {'quick' if base['quick'] else 'full'}, commit {base['commit']}, "
              f"{base['date']} (rows under each row marked 'base')")
    if report.get("note"):
        print(f"note: {report['note']}")
    print("lengths cm, angles deg, td/T touchdown/T, sat torque saturation %, slip stance slip p95, qpf QP failures;"
          " '!' worse than the baseline\n")
    print("\n".join(table_lines(report["scenarios"])))
    flags = flag_lines(report["scenarios"])
    print(f"\nworse than the baseline ({len(flags)}):" if flags else "\nnothing worse than the baseline")
    for f in flags:
        print(f"  WORSE {f}")
    for r in report["scenarios"]:
        for fr in r.get("failed_runs") or []:
            print(f"  ERROR {r['scenario']} / {fr['run']}: {fr['status']}: {fr.get('message')}  replay: {fr['replay']}")


def open_folder(args: argparse.Namespace) -> str:
    """Take the gauntlet folder: a harness.batch folder with its manifest (the form and
    ``--duration`` must match to resume; the scenarios and code versions are recorded), or a
    plain folder with an older harness.batch. ``--report-only`` reads the folder as it is."""
    if args.report_only:
        if not os.path.isdir(os.path.join(args.out, "runs")):
            usage_error(f"--report-only: {args.out!r} holds no runs/ folder")
        return os.path.abspath(args.out)
    if open_batch is None:
        if args.overwrite and os.path.isdir(os.path.join(args.out, "runs")):
            import shutil

            shutil.rmtree(os.path.join(args.out, "runs"))
        os.makedirs(args.out, exist_ok=True)
        return os.path.abspath(args.out)
    options = {"quick": args.quick, "duration": args.duration}
    extent = {"scenarios": args.only or scenario_names(args.quick), "code_versions": [code_version()]}
    return os.path.abspath(open_batch(args, "gauntlet", options, extent=extent, owned=("runs", "user-plant"),
                                      extra=("report.json", "report.md", FRESH_FILE)))


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    out = open_folder(args)
    scenarios = selected_scenarios(args, out)
    specs = make_specs(scenarios, out, args.duration)
    stale = stale_runs(specs)
    if stale:
        usage_error(f"{len(stale)} run folder(s) in {args.out} hold runs of other arguments (e.g. {stale[0]}): "
                    "use another --out")
    print_scenarios(scenarios, specs, args.quick)
    t0 = time.perf_counter()
    records, stopped = (finished_records(specs), False) if args.report_only else run_records(specs, args)
    report = make_report(args, records, scenarios, specs, time.perf_counter() - t0, stopped)
    write_json(os.path.join(out, "report.json"), report)
    with open(os.path.join(out, "report.md"), "w") as fh:
        fh.write(markdown_report(report))
    print_report(report)
    print(f"\n-> {os.path.join(out, 'report.json')}, {os.path.join(out, 'report.md')}")
    if stopped:
        return EXIT_STOPPED
    return EXIT_ERRORS if report["runs_errored"] or report["runs_done"] < len(specs) else 0


if __name__ == "__main__":
    sys.exit(main())
