"""The paper report (harness.paper, harness.paper_report, examples/experiment.py all): run lists,
per-run measures, verdict rules, and one quick report end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness.paper import (CLAIMS, TOL, convergence_time, drift, judge, paper_runs, transient_peak,
                           worst_plateau_error)
from harness.paper_report import summary_table

from example_runs import run_script

ALL = ("hlip", "adaptive-state", "adaptive-output")


def test_runs_cover_e1_to_e7_and_e7_has_no_hlip():
    for quick in (False, True):
        runs = paper_runs(ALL, quick)
        assert {r.experiment for r in runs} == set(CLAIMS) == {f"E{i}" for i in range(1, 8)}
        assert not [r for r in runs if r.experiment == "E7" and r.controller == "hlip"]
        assert all("--safeguards" in r.args for r in runs if r.experiment == "E7")
        labels = [r.label for r in runs]
        assert len(labels) == len(set(labels))
    full = paper_runs(ALL)
    gammas = sorted({float(r.variant[5:]) for r in full if r.experiment == "E7"})
    assert gammas[0] == 0.05 and gammas[-1] == 5.0  # the range, 0.05 to 5 I
    assert {r.variant for r in full if r.experiment == "E5"} == {"Fx25", "Fx50", "Fx75", "Fx100", "Fy25", "Fy50"}


def test_worst_plateau_error_is_the_largest_component():
    assert worst_plateau_error([{"error": [0.01, -0.07]}, {"error": None}, {"error": [0.03, 0.0]}]) == 0.07
    assert worst_plateau_error([{"error": None}]) is None


def test_drift_over_steps_80_to_100_and_the_quick_split():
    t = np.arange(120) * 0.3
    fh = np.zeros((120, 3))
    fh[:, 0] = 0.01 * np.arange(120) ** 1.0  # 1 cm a step: 0.0333 m/s
    d = drift(t, fh, quick=False)
    assert d["steady"] == pytest.approx(0.01 / 0.3)
    assert d["transient"] == pytest.approx(0.01 / 0.3)
    fh[:81, 0] = 0.0  # stands still to step 80, then drifts
    d = drift(t, fh, quick=False)
    assert d["transient"] == pytest.approx(0.0) and d["steady"] > 0.0
    q = drift(t[:50], fh[:50], quick=True)
    assert set(q) == {"transient", "steady"}


def test_convergence_time_and_transient_peak():
    t = np.arange(0, 20, 0.3)
    v = np.where(t < 14.0, 0.6, 1.0)  # forward velocity reaches the 1.0 command at 14 s
    fh = np.zeros((len(t), 3))
    fh[1:, 0] = np.cumsum(v[1:] * np.diff(t))
    c = convergence_time(t, fh, 1.0, 10.0, 20.0)
    assert c is not None and 4.0 <= c <= 6.5
    assert convergence_time(t, fh, 0.5, 10.0, 20.0) is None  # never within 0.05 of 0.5
    assert transient_peak(t, fh, 1.0, 10.0, 20.0) == pytest.approx(0.4, abs=1e-9)


def _runs(values, fell=False, **extra):
    return [{"value": v, "fell": fell, "fall_time_s": 7.0 if fell else None, **extra} for v in values]


def test_verdicts_follow_the_claims():
    e1, e2, e4 = CLAIMS["E1"], CLAIMS["E2"], CLAIMS["E4"]
    assert judge(e1, "adaptive-state", _runs([0.01, 0.03]), {})[0] == "reproduced"
    assert judge(e1, "adaptive-state", _runs([TOL + 0.02]), {})[0] == "differs"
    assert judge(e1, "adaptive-state", _runs([0.01], fell=True), {})[0] == "differs"
    peers = {"adaptive-state": _runs([0.02]), "adaptive-output": _runs([0.01])}
    assert judge(e1, "hlip", _runs([0.2]), peers)[0] == "reproduced"
    assert judge(e1, "hlip", _runs([0.005]), peers)[0] == "differs"
    assert judge(e1, "hlip", _runs([0.03]), peers)[0] == "differs"  # above the adaptive ones, within TOL
    assert judge(e2, "hlip", _runs([0.4], fell=True), {})[0] == "reproduced"
    verdict, reason = judge(e2, "hlip", _runs([0.06]), {})
    assert verdict == "differs" and "0.060" in reason
    assert judge(e4, "hlip", _runs([-0.9]), {})[0] == "reproduced"
    assert judge(e4, "hlip", _runs([0.2]), {})[0] == "differs"
    assert judge(CLAIMS["E3"], "hlip", _runs([0.2]), {})[0] == "no claim"
    state = _runs([0.04], u_cmd_offset_m=0.002, u_actual_offset_m=-0.03)
    assert judge(CLAIMS["E3"], "adaptive-state", state, {})[0] == "reproduced"
    out = _runs([0.02], u_cmd_offset_m=0.03, u_actual_offset_m=0.001)
    assert judge(CLAIMS["E3"], "adaptive-output", out, {"adaptive-state": state})[0] == "reproduced"
    assert judge(CLAIMS["E7"], "adaptive-output", _runs([None], unstable=True), {})[0] == "unstable"
    assert judge(CLAIMS["E7"], "adaptive-output", _runs([3.0], unstable=False), {})[0] == "converges"


@pytest.mark.slow
def test_all_quick_writes_the_report_and_resumes(tmp_path):
    # one controller, 2 s runs: the plumbing of `all --quick` (the full quick report: docs/results/paper)
    out = tmp_path / "paper"
    args = ("all", "--quick", "--backend", "mujoco", "--controllers", "adaptive-state", "--duration", "2",
            "--jobs", "2", "--no-progress", "--no-plot", "--out", str(out))
    res = run_script("experiment", *args)
    assert res.returncode == 0, res.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    assert [e["id"] for e in report["experiments"]] == [f"E{i}" for i in range(1, 8)]
    assert report["runs_done"] == report["runs_planned"] == 12
    for e in report["experiments"]:
        assert e["results"], e["id"]
        for r in e["results"]:
            assert r["engine"] == "mujoco" and r["controller"] == "adaptive-state"
            assert {"mean", "spread", "verdict"} <= set(r)
            assert set(r["spread"]) == {"std", "min", "max"}
        assert (out / e["figure"]).is_file()
    md = (out / "report.md").read_text()
    assert "## E7" in md and "| verdict |" in md
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs_done"] == 12 and summary["status"] in ("completed", "fell")
    # the same command again runs nothing; another form is refused, naming it
    again = run_script("experiment", *args)
    assert again.returncode == 0 and "12 of 12" in again.stdout
    other = run_script("experiment", *[a for a in args if a != "--quick"])
    assert other.returncode == 2 and "quick" in other.stderr


def test_summary_table_folds_variants():
    report = {"engines": ["mujoco"], "experiments": [
        {"id": "E5", "results": [
            {"engine": "mujoco", "controller": "hlip", "variant": "Fx25", "runs": 1, "falls": 0, "mean": 0.1,
             "verdict": "reproduced"},
            {"engine": "mujoco", "controller": "hlip", "variant": "Fx100", "runs": 1, "falls": 1, "mean": None,
             "verdict": "reproduced"},
            {"engine": "mujoco", "controller": "adaptive-state", "variant": "Fx25", "runs": 1, "falls": 0,
             "mean": 0.01, "verdict": "reproduced"},
            {"engine": "mujoco", "controller": "adaptive-state", "variant": "Fx100", "runs": 1, "falls": 0,
             "mean": 0.09, "verdict": "differs"}]}]}
    line = summary_table(report).splitlines()[-1]
    assert "(1/2 fell)" in line and "+0.090 differs" in line and "--" in line


def test_the_generated_tables_are_those_of_the_committed_report():
    """README.md's E1-E7 summary and docs/paper.md's tables are what the one generator writes
    from docs/results/paper/report.json (the documented command rewrites both)."""
    import os

    from harness.paper_report import paper_section, readme_summary, regenerate_command

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with open(os.path.join(repo, "docs", "results", "paper", "report.json")) as fh:
        report = json.load(fh)
    with open(os.path.join(repo, "README.md")) as fh:
        readme = fh.read()
    with open(os.path.join(repo, "docs", "paper.md")) as fh:
        page = fh.read()
    command = regenerate_command("docs/results/paper")
    assert readme_summary(report, "docs/results/paper") in readme, f"README's summary differs: {command}"
    assert paper_section(report, "docs/results/paper") in page, f"docs/paper.md's tables differ: {command}"
    assert command in page
    for ex in report["experiments"]:
        assert os.path.isfile(os.path.join(repo, "docs", "results", "paper", ex["figure"])), ex["figure"]


def test_the_documented_command_rewrites_both_files(tmp_path):
    """``python -m harness.paper_report docs/results/paper/report.json --readme README.md`` run on
    copies with their generated blocks emptied gives back the committed files byte for byte."""
    import os
    import shutil

    from harness.paper_report import PAPER_BEGIN, PAPER_END, SUMMARY_BEGIN, SUMMARY_END, main

    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    (tmp_path / "docs" / "results" / "paper").mkdir(parents=True)
    shutil.copy(os.path.join(repo, "docs", "results", "paper", "report.json"), tmp_path / "docs" / "results" / "paper")
    committed = {}
    for rel, begin, end in (("README.md", SUMMARY_BEGIN, SUMMARY_END), ("docs/paper.md", PAPER_BEGIN, PAPER_END)):
        with open(os.path.join(repo, rel)) as fh:
            committed[rel] = text = fh.read()
        a, b = text.index(begin), text.index(end) + len(end)
        (tmp_path / rel).write_text(text[:a] + begin + "\nstale\n" + end + text[b:])
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        assert main(["docs/results/paper/report.json", "--readme", "README.md"]) == 0
    finally:
        os.chdir(cwd)
    for rel, text in committed.items():
        assert (tmp_path / rel).read_text() == text, rel
    # a file without its markers is refused in one line, and neither file is written
    (tmp_path / "docs" / "paper.md").write_text("no markers\n")
    before = (tmp_path / "README.md").read_text().replace(SUMMARY_BEGIN, SUMMARY_BEGIN + "\nold")
    (tmp_path / "README.md").write_text(before)
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path / "docs" / "results" / "paper" / "report.json"), "--readme", str(tmp_path / "README.md")])
    assert exc.value.code == 2
    assert (tmp_path / "README.md").read_text() == before
