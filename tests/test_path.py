"""examples/path.py: pure pursuit of a path by the walking controller (real QP and MuJoCo)."""

import json

import numpy as np
import pytest
from example_runs import run_example, run_in_process, run_script

from harness.commands import load_waypoints


def test_waypoint_files(tmp_path):
    good = tmp_path / "good.csv"
    good.write_text("x,y\n0,0\n1,0\n# a comment\n1,0.5\n")
    assert load_waypoints(str(good)) == pytest.approx(np.array([[0, 0], [1, 0], [1, 0.5]]))
    assert len(load_waypoints("square")) == 5  # closed: back to the start
    for text, match in (("0,0\n1,zero\n", "line 2"), ("0,0\n", "n >= 2"), ("0,0\n0,0\n", "coincide"),
                        ("0,0\nnan,1\n", "finite")):
        bad = tmp_path / "bad.csv"
        bad.write_text(text)
        with pytest.raises(ValueError, match=match):
            load_waypoints(str(bad))
    with pytest.raises(ValueError, match="not 'square', 'figure8' or a CSV file"):
        load_waypoints(str(tmp_path / "missing.csv"))


@pytest.mark.parametrize("args", [["--path", "nowhere.csv"], ["--speed", "9"], ["--speed", "nan"],
                                  ["--path", "square", "--duration", "1"]])
def test_bad_options_are_one_line(tmp_path, args):
    run = run_script if args == ["--path", "nowhere.csv"] else run_in_process  # (one in a child, the others here)
    res = run("path", *args, "--out", str(tmp_path / "run"))
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) <= 3 and "Traceback" not in res.stderr and "error" in res.stderr
    assert not (tmp_path / "run" / "summary.json").exists()


@pytest.mark.slow
def test_short_path_with_a_corner(tmp_path):
    """A 1 m leg, a 90 degree corner and 0.5 m more: cross-track error of the COM under 0.15 m."""
    wp = tmp_path / "corner.csv"
    wp.write_text("0,0\n1,0\n1,0.5\n")
    out = tmp_path / "run"
    summary = run_example("path", out, "--path", str(wp), "--no-plot")
    assert json.loads((out / "summary.json").read_text())["cross_track_max_m"] == summary["cross_track_max_m"]
    assert not summary["fell"] and summary["finished"]
    assert summary["cross_track_max_m"] < 0.15
    assert summary["final_heading_rad"] == pytest.approx(np.pi / 2, abs=0.35)


@pytest.mark.slow
def test_short_path_with_the_estimator(tmp_path):
    """The same corner with --estimator inekf: the follower sees the filter's pose; the summary has
    the plant's own cross-track error beside the estimate's and the estimation figures."""
    wp = tmp_path / "corner.csv"
    wp.write_text("0,0\n1,0\n1,0.5\n")
    summary = run_example("path", tmp_path / "run", "--path", str(wp), "--estimator", "inekf")
    assert summary["estimator"] == "inekf" and not summary["fell"] and summary["finished"]
    assert summary["cross_track_true_max_m"] < 0.2
    assert summary["estimation"]["velocity_rms_m_per_s"] < 0.05
    assert summary["estimator_update_time"]["median_us"] > 0
