"""examples/sweep.py: plants x controllers on a local pool and on Ray, resumable, one report."""

import json
import os

import pytest
from example_runs import run_in_process, run_script

from harness import sweeps
from harness.results import finished_summary


def sweep_main(args: list[str]) -> dict:
    """``examples/sweep.py args`` as a child process; its summary.json."""
    res = run_script("sweep", *args)
    out = args[args.index("--out") + 1]
    assert res.returncode == 0, res.stderr[-3000:]
    with open(os.path.join(out, "summary.json")) as fh:
        return json.load(fh)

SHORT = ["--plants", "3", "--controllers", "hlip", "adaptive-state", "--duration", "2.2", "--no-progress", "--no-plot"]


def groups_without_paths(report):
    return [{k: v for k, v in g.items()} for g in report["groups"]]


def read_report(out):
    with open(os.path.join(out, "report.json")) as fh:
        return json.load(fh)


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory):
    """The SHORT sweep on the local pool, run once for this file: its folder, its summary and
    its report as written (both tests below read it; the first one then resumes it)."""
    out = str(tmp_path_factory.mktemp("sweep") / "pool")
    summary = sweep_main([*SHORT, "--jobs", "2", "--out", out])
    return out, summary, read_report(out)


@pytest.mark.slow
def test_short_sweep_on_the_local_pool_resumes_and_reports(pool_sweep):
    out, summary, rep = pool_sweep
    rep = json.loads(json.dumps(rep))  # (a copy: the fixture's stays as the sweep wrote it)
    assert rep["runs_done"] == rep["runs_planned"] == 6
    groups = {(g["controller"], g["scenario"]): g for g in rep["groups"]}
    assert set(groups) == {("hlip", "e1"), ("adaptive-state", "e1")}
    for g in groups.values():
        assert g["runs"] == 3 and g["errors"] == 0 and 0 <= g["falls"] <= 3
        lo, hi = g["fall_rate_ci95"]
        assert 0.0 <= lo <= g["fall_rate"] <= hi <= 1.0
    runs = sorted(os.listdir(os.path.join(out, "runs")))
    assert runs[0] == "e1-adaptive-state-plant0" and len(runs) == 6
    for r in runs:  # every run is a normal result folder
        for f in ("summary.json", "timeseries.npz", "plot.png"):
            assert os.path.isfile(os.path.join(out, "runs", r, f))
        with open(os.path.join(out, "runs", r, "summary.json")) as fh:
            s = json.load(fh)
        assert s["plant"]["seed"] in (0, 1, 2) and s["status"] in ("completed", "fell")
    for f in ("summary.json", "plot.png"):
        assert os.path.isfile(os.path.join(out, f))
    assert summary["runs"] == 6
    # resumable: a second call finds every run finished and reproduces the report
    mtime = os.path.getmtime(os.path.join(out, "runs", runs[0], "summary.json"))
    sweep_main([*SHORT, "--jobs", "2", "--out", out])
    assert os.path.getmtime(os.path.join(out, "runs", runs[0], "summary.json")) == mtime
    assert read_report(out)["groups"] == rep["groups"]
    # a run interrupted earlier (status interrupted) is run again
    path = os.path.join(out, "runs", runs[0], "summary.json")
    with open(path) as fh:
        s = json.load(fh)
    s["status"] = "interrupted"
    with open(path, "w") as fh:
        json.dump(s, fh)
    assert finished_summary(os.path.dirname(path)) is None


@pytest.mark.slow
def test_pool_and_ray_give_the_same_groups(tmp_path, pool_sweep):
    """(The pool's sweep is the one of the test above: the report it wrote, before its resume.)"""
    pytest.importorskip("ray")
    ray = str(tmp_path / "ray")
    sweep_main([*SHORT, "--jobs", "2", "--ray", "--out", ray])
    a, b = pool_sweep[2], read_report(ray)
    assert a["executor"] == "local-pool:2" and b["executor"] == "ray-local:2"
    assert a["groups"] == b["groups"]


def test_bad_sweep_arguments_are_refused(tmp_path):
    for k, (bad, msg) in enumerate(((["--plants", "0"], "--plants"), (["--factors", "mass,wind"], "unknown factor"),
                                    (["--jobs", "0"], "--jobs"), (["--controllers", "pid"], "invalid choice"))):
        # (the first in a child process, the others in this one)
        res = (run_script if k == 0 else run_in_process)("sweep", *bad, "--out", str(tmp_path / "x"))
        assert res.returncode == 2 and msg in res.stderr, (bad, res.stderr)


def test_report_statistics():
    assert sweeps.wilson(0, 10)[0] == 0.0 and 0.25 < sweeps.wilson(0, 10)[1] < 0.35
    lo, hi = sweeps.wilson(5, 10)
    assert lo < 0.5 < hi
    rec = {"plateaus": [{"error": [0.01, -0.07]}, {"error": None}, {"error": [0.02, 0.0]}]}
    assert sweeps.worst_plateau_error(rec) == pytest.approx(0.07)


def test_report_pairs_adaptive_falls_with_hlip_on_the_same_plant():
    def rec(controller, plant, fell, err):
        return {"labels": {"controller": controller, "scenario": "e1", "factor": "all", "plant": plant},
                "status": "fell" if fell else "completed", "fell": fell, "sim_time_s": 10.0 if fell else 41.5,
                "qp_failures": 0, "plateaus": [{"error": [err, 0.0]}], "command": f"python examples/walk.py {plant}"}

    records = [rec("hlip", "p0", False, 0.3), rec("hlip", "p1", True, 0.0),
               rec("adaptive-state", "p0", True, 0.0), rec("adaptive-state", "p1", True, 0.0),
               rec("adaptive-output", "p0", False, 0.02), rec("adaptive-output", "p1", False, 0.04)]
    groups = {g["controller"]: g for g in sweeps.report(records)}
    assert groups["adaptive-state"]["fell_where_hlip_did_not"] == ["p0"]
    assert groups["adaptive-state"]["falls"] == 2 and groups["adaptive-state"]["plateau_error_median"] is None
    assert groups["adaptive-output"]["within_target_fraction"] == 1.0
    assert groups["hlip"]["plateau_error_median"] == pytest.approx(0.3)
    assert groups["adaptive-state"]["worst"][0]["fell"] and "walk.py" in groups["adaptive-state"]["worst"][0]["replay"]


def test_report_counts_start_falls_and_runs_within_target_on_every_plateau():
    def rec(plant, fell, t, errs):
        pls = [{"window_s": [8.5, 11.5], "error": errs[0]}, {"window_s": [18.5, 21.5], "error": errs[1]}]
        return {"labels": {"controller": "hlip", "scenario": "e1", "factor": "all", "plant": plant, "plant_seed": t},
                "status": "fell" if fell else "completed", "fell": fell, "sim_time_s": t, "qp_failures": 0,
                "plateaus": pls, "command": "python examples/walk.py"}

    records = [rec("a", True, 9.8, [[0.7, 0.3], None]),            # fell in the start window
               rec("b", True, 15.0, [[0.01, 0.0], None]),          # fell after it
               rec("c", False, 41.5, [[0.01, 0.02], [0.049, 0.0]]),  # within on every plateau
               rec("d", False, 41.5, [[0.01, 0.02], [0.051, 0.0]])]  # one plateau over the target
    g = sweeps.report(records)[0]
    assert g["falls"] == 2 and g["start_falls"] == 1 and g["start_fell_plant_seeds"] == [9.8]
    assert g["within_target_runs"] == 1
    assert sweeps.start_end_s(records[0]) == 11.5 and sweeps.start_end_s({"plateaus": []}) is None
