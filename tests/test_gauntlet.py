"""benchmarks/gauntlet.py: the comparison with a baseline, the flags, the table (synthetic
reports), the scenario lists, and one tiny gauntlet end to end (a child process).

The script is loaded from its file (benchmarks/ is not a package; no sys.path change).
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys

import pytest

from harness.experiments import experiment_runs
from harness.quality import QUALITY_KEYS

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(REPO, "benchmarks", "gauntlet.py")


def _load():
    spec = importlib.util.spec_from_file_location("gauntlet_under_test", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # (dataclasses look their module up)
    spec.loader.exec_module(module)
    return module


g = _load()


def quality(**values) -> dict:
    q = dict.fromkeys(QUALITY_KEYS, 0.0)
    q.update(com_height_error_rms_m=0.05, com_height_error_max_m=0.1, pelvis_roll_max_deg=5.0,
             pelvis_pitch_max_deg=5.0, touchdown_ratio_median=1.0, torque_saturation_share=0.02,
             stance_slip_p95_m=0.01, qp_failures=0)
    q.update(values)
    return q


def row(scenario="e1-short", controller="adaptive-state", engine="mujoco", runs=1, falls=0, worst=0.03,
        source="completed", **q) -> dict:
    return {"scenario": scenario, "controller": controller, "engine": engine, "runs": runs, "falls": falls,
            "worst_error": worst, "quality_median": quality(**q), "quality_from": source}


def record(run: str, fell=False, status=None, worst=0.02, kind="walk", **q) -> dict:
    return {"status": status or ("fell" if fell else "completed"), "fell": fell, "sim_time_s": 10.0,
            "wall_time_s": 30.0, "plateaus": [{"error": [worst, -worst / 2]}, {"error": None}],
            "quality": quality(**q), "out": f"/nonexistent/{run}", "command": f"python examples/walk.py {run}",
            "labels": {"scenario": "s", "controller": "hlip", "engine": "mujoco", "run": run, "kind": kind}}


# ---------------------------------------------------------------- thresholds and flags
def test_floors_by_unit():
    assert g.floor_of("com_height_error_rms_m") == 0.005
    assert g.floor_of("pelvis_roll_max_deg") == 0.5
    assert g.floor_of("torque_saturation_share") == 0.01
    assert g.floor_of("worst_error") == 0.01 and g.floor_of("drift_steps_0_80_m_per_s") == 0.01
    assert g.floor_of("touchdown_ratio_median") == 0.05 and g.floor_of("qp_failures") == 0.5
    with pytest.raises(ValueError):
        g.floor_of("something_else")


def test_a_figure_is_flagged_above_1_2_times_the_baseline_plus_its_floor():
    base = row(com_height_error_rms_m=0.05, pelvis_roll_max_deg=5.0)
    limit_rms, limit_roll = 1.2 * 0.05 + 0.005, 1.2 * 5.0 + 0.5
    assert g.compare_row(row(com_height_error_rms_m=limit_rms - 1e-6, pelvis_roll_max_deg=limit_roll - 1e-6), base) == []
    flags = g.compare_row(row(com_height_error_rms_m=limit_rms + 1e-4, pelvis_roll_max_deg=limit_roll + 0.01), base)
    assert {f["what"] for f in flags} == {"com_height_error_rms_m", "pelvis_roll_max_deg"}
    rms = next(f for f in flags if f["what"] == "com_height_error_rms_m")
    assert rms["baseline"] == 0.05 and rms["limit"] == pytest.approx(limit_rms)


def test_the_floor_keeps_small_figures_from_flagging_noise():
    base = row(torque_saturation_share=0.0, qp_failures=0, worst=0.01)
    # limits: share 1.2 * 0 + 0.01, QP failures 0 + 0.5, worst plateau error 1.2 * 0.01 + 0.01 m/s
    assert g.compare_row(row(torque_saturation_share=0.009, worst=0.021), base) == []
    flags = g.compare_row(row(torque_saturation_share=0.011, qp_failures=1, worst=0.023), base)
    assert {f["what"] for f in flags} == {"torque_saturation_share", "qp_failures", "worst_error"}


def test_better_figures_and_the_com_height_mean_are_not_flagged():
    base = row(com_height_error_max_m=0.1, com_height_mean_m=0.75)
    assert g.compare_row(row(com_height_error_max_m=0.01, com_height_mean_m=0.95), base) == []


def test_the_touchdown_ratio_is_compared_by_its_distance_from_one():
    base = row(touchdown_ratio_median=1.1)   # 0.1 late: limit 1.2 * 0.1 + 0.05 = 0.17 off one
    assert g.compare_row(row(touchdown_ratio_median=0.85), base) == []   # 0.15 early
    flags = g.compare_row(row(touchdown_ratio_median=0.82), base)        # 0.18 early
    assert [f["what"] for f in flags] == ["touchdown_ratio_median"]


def test_more_falls_are_flagged_fewer_are_not_and_figures_compare_like_with_like():
    base = row(runs=4, falls=1)
    flags = g.compare_row(row(runs=4, falls=2), base)
    assert [f["what"] for f in flags] == ["falls"] and flags[0]["baseline"] == "1/4"
    assert g.compare_row(row(runs=4, falls=0), base) == []
    # every run fell now, none before: the falls are flagged, the fallen runs' figures are not compared
    flags = g.compare_row(row(runs=1, falls=1, source="fell", pelvis_roll_max_deg=40.0), row())
    assert [f["what"] for f in flags] == ["falls"]


def test_drift_and_cross_track_are_compared():
    base = {**row(), "drift_m_per_s": {"steps_0_80": 0.05}, "cross_track_rms_m": 0.12, "cross_track_max_m": 0.3}
    now = {**row(), "drift_m_per_s": {"steps_0_80": 0.08}, "cross_track_rms_m": 0.12, "cross_track_max_m": 0.4}
    assert {f["what"] for f in g.compare_row(now, base)} == {"drift_steps_0_80_m_per_s", "cross_track_max_m"}


def test_rows_are_matched_with_the_baseline_by_scenario_controller_and_engine():
    rows = [row(), row(engine="pybullet", pelvis_pitch_max_deg=50.0), row(controller="hlip")]
    baseline = {"quick": True, "scenarios": [row(), row(engine="pybullet"), row(scenario="e1", controller="hlip")]}
    assert g.attach_baseline(rows, baseline) == 2
    assert rows[0]["baseline"]["engine"] == "mujoco" and rows[0]["flags"] == []
    assert [f["what"] for f in rows[1]["flags"]] == ["pelvis_pitch_max_deg"]
    assert rows[2]["baseline"] is None and rows[2]["flags"] == []
    assert "pybullet" in g.flag_text(rows[1], rows[1]["flags"][0]) and "50" in g.flag_text(rows[1], rows[1]["flags"][0])


# ---------------------------------------------------------------- rows from records, the table
def test_a_row_from_run_records():
    recs = [record("a", worst=0.02, pelvis_roll_max_deg=4.0), record("b", worst=0.04, pelvis_roll_max_deg=6.0),
            record("c", fell=True, worst=0.5, pelvis_roll_max_deg=40.0),
            {**record("d"), "status": "error", "message": "exit 1"}]
    r = g.group_row(("s", "hlip", "mujoco"), recs)
    assert (r["runs"], r["falls"], r["errors"]) == (3, 1, 1)
    assert r["worst_error"] == 0.04                               # over the runs that did not fall
    assert r["quality_median"]["pelvis_roll_max_deg"] == 5.0 and r["quality_from"] == "completed"
    assert [f["run"] for f in r["failed_runs"]] == ["d"] and r["fell_runs"][0]["run"] == "c"
    every_run_fell = g.group_row(("s", "hlip", "mujoco"), [record("c", fell=True, worst=0.5, pelvis_roll_max_deg=40.0)])
    assert every_run_fell["quality_from"] == "fell" and every_run_fell["quality_median"]["pelvis_roll_max_deg"] == 40.0


def test_path_rows_carry_the_cross_track_median():
    recs = [{**record(k, kind="path"), "cross_track_rms_m": v, "cross_track_max_m": 2 * v, "finished": True}
            for k, v in (("a", 0.1), ("b", 0.3), ("c", 0.2))]
    r = g.group_row(("square", "hlip", "mujoco"), recs)
    assert r["cross_track_rms_m"] == 0.2 and r["cross_track_max_m"] == 0.4 and r["finished"] == 3


def test_the_table_marks_flagged_figures_and_shows_the_baseline_row():
    rows = [row(pelvis_roll_max_deg=9.0), row(controller="hlip")]
    g.attach_baseline(rows, {"scenarios": [row(pelvis_roll_max_deg=5.0, worst=0.123)]})
    lines = g.table_lines(rows)
    assert len(lines) == 1 + 3                                    # header, row, its base row, the unmatched row
    assert "9.0!" in lines[1] and "5.0" in lines[2] and "base" in lines[2] and "0.123" in lines[2]
    assert "!" not in lines[3]
    md = g.table_lines(rows, markdown=True)
    assert md[1].startswith("|---") and len(md) == 2 + 3 and all(m.count("|") == md[0].count("|") for m in md)


# ---------------------------------------------------------------- scenarios
def test_the_e5_runs_are_those_of_experiment_e5():
    for axis, force in (("x", 50), ("x", 100), ("y", 25), ("y", 50)):
        run = next(r for r in experiment_runs("e5", ("adaptive-state",), [float(force)], [])
                   if r.label == f"adaptive-state-F{axis}{force}")
        assert g.e5_args(axis, force) == tuple(run.args)


def test_scenario_lists_and_run_names():
    quick = g.make_specs(g.quick_scenarios(), "/tmp/g", None)
    assert g.scenario_names(True) == ["e1-short", "plants-short", "e5-fx50", "g1", "go2", "bolt", "square",
                                      "fresh-plants"]
    assert len(quick) == 3 + 4 + 1 + 1 + 1 + 1 + 1           # (no fresh plants drawn here)
    assert len(g.make_specs(g.quick_scenarios(range(10**4, 10**4 + 8)), "/tmp/g", None)) == len(quick) + 8
    full = g.make_specs(g.full_scenarios(("u.xml", "u.toml")), "/tmp/g", None)
    assert len({s.out for s in full}) == len(full) == 6 + 60 + 12 + 6 + 3 + 6 + 3 + 3 + 3 + 3 + 6 + 6 + 6
    assert {s.out for s in quick}.isdisjoint(g.make_specs(g.quick_scenarios(), "/tmp/g", 4.0)[i].out
                                            for i in range(len(quick)))   # a --duration run never reuses a folder
    user = next(s for s in full if s.labels["scenario"] == "user-plant")
    assert ("--plant", "u.xml", "--plant-map", "u.toml") == user.argv[4:8]


def test_a_folder_of_other_arguments_is_found(tmp_path):
    spec = g.make_specs(g.quick_scenarios()[:1], str(tmp_path), None)[0]
    os.makedirs(spec.out)
    with open(os.path.join(spec.out, "summary.json"), "w") as fh:
        json.dump({"status": "completed", "argv": [*spec.argv, "--out", spec.out, "--overwrite"]}, fh)
    assert g.stale_runs([spec]) == []
    with open(os.path.join(spec.out, "summary.json"), "w") as fh:
        json.dump({"status": "completed", "argv": [*spec.argv, "--duration", "3", "--out", spec.out]}, fh)
    assert g.stale_runs([spec]) == [spec.out]


def test_bad_options_are_one_line_and_exit_2(tmp_path):
    for args in (["--quick", "--only", "e1"], ["--jobs", "0"], ["--duration", "1"], ["--baseline", "nope.json"]):
        res = subprocess.run([sys.executable, SCRIPT, *args, "--out", str(tmp_path / "g")], capture_output=True,
                             text=True, timeout=60)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, (args, res.stderr)


# ---------------------------------------------------------------- end to end
@pytest.mark.slow
def test_one_tiny_scenario_end_to_end_and_resumed(tmp_path):
    """``--quick --only e5-fx50 --duration 4``: one 4 s walk.py run (about 20 s; quality over its last second), a report, a flag
    against a synthetic baseline, then the same command again resumes (runs nothing), and the
    folder refuses a resume with another ``--duration`` (its batch manifest)."""
    base = tmp_path / "base.json"
    base_row = {**row(scenario="e5-fx50", worst=None, com_height_error_rms_m=0.0, com_height_error_max_m=0.0),
                "runs": 1, "falls": 0, "drift_m_per_s": {}}
    base.write_text(json.dumps({"quick": True, "commit": "abc", "scenarios": [base_row]}))
    out = tmp_path / "g"
    cmd = [sys.executable, SCRIPT, "--quick", "--only", "e5-fx50", "--duration", "4", "--jobs", "1",
           "--no-progress", "--out", str(out), "--baseline", str(base)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    report = json.loads((out / "report.json").read_text())
    assert report["quick"] and report["runs_done"] == 1 and report["scenarios_run"] == ["e5-fx50"]
    (entry,) = report["scenarios"]
    for key in ("scenario", "controller", "engine", "runs", "falls", "worst_error", "quality_median", "flags"):
        assert key in entry
    assert (entry["scenario"], entry["controller"], entry["engine"], entry["runs"]) == \
        ("e5-fx50", "adaptive-state", "mujoco", 1)
    assert set(entry["quality_median"]) == set(QUALITY_KEYS) and "drift_m_per_s" in entry
    flags = entry["flags"]   # against a baseline of (mostly) zero figures
    assert flags and all(f["value"] > f["limit"] for f in flags)
    assert {"pelvis_roll_rms_deg", "swing_tracking_rms_m"} <= {f["what"] for f in flags}
    assert f"WORSE e5-fx50 / adaptive-state / mujoco: {flags[0]['what']}" in res.stdout
    assert "| e5-fx50 | adaptive-state | mujoco |" in (out / "report.md").read_text()
    summary = out / "runs" / "e5-fx50-adaptive-state-mujoco-d4" / "summary.json"
    stamp = summary.stat().st_mtime
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and summary.stat().st_mtime == stamp    # resumed: the run is not repeated
    assert json.loads((out / "report.json").read_text())["scenarios"][0]["quality_median"] == entry["quality_median"]
    other = subprocess.run([*cmd[:cmd.index("--duration")], "--duration", "5", *cmd[cmd.index("--duration") + 2:]],
                           capture_output=True, text=True, timeout=120)
    assert other.returncode == 2 and "duration" in other.stderr and len(other.stderr.strip().splitlines()) == 1
