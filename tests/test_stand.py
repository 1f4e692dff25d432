"""The TSC-QP makes Cassie (line feet, springs, closed loops) and G1 (flat feet) stand.

These run the real engines and the real QP through ``examples/stand.py`` (a child process).
The quiet stances are one 5-s run per robot and engine for the whole test session
(``shared_run`` in tests/conftest.py: tests/test_robots_own.py checks the same G1 run); they
were 20 s (Cassie) and 10 s (G1), and every maximum they check is reached in the first
seconds (the settling after the start; measured on 20-s runs, see docs/testing.md). Runs that
nobody's figure is looked at take ``--no-plot``; the COM dip and the fall below draw theirs.
"""

import numpy as np
import pytest
from example_runs import load_series, run_example, run_script


def run(tmp_path, *args):
    out = tmp_path / "run"
    summary = run_example("stand", out, *args)
    return summary, load_series(out)


def drew_its_plot(folder, summary) -> bool:
    """plot.png is the run's figure (not the placeholder of a failed or skipped plot)."""
    return "plot_error" not in summary and (folder / "plot.png").stat().st_size > 20_000


def check_quiet_stance(summary):
    assert not summary["fell"]
    assert summary["max_height_error_m"] < 0.02
    assert summary["max_tilt_deg"] < 2.0
    assert summary["qp_solved_fraction"] >= 0.999


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_cassie_stands_5s(shared_run, backend):
    _, summary, series = shared_run("stand", "--backend", backend, "--duration", "5", "--no-plot")
    check_quiet_stance(summary)
    assert summary["sim_time_s"] == pytest.approx(5.0) and len(series["t"]) == 5000


# Sideways the feet are 0.26 m apart; forward the line feet are 0.18 m long, which caps the
# push a standing Cassie can resist (static limit m g 0.09 / 0.83 = 35 N; measured 32.5 N for
# 0.5 s, see benchmarks/bench_push.py). 40 N forward needs a step, not a stance controller.
@pytest.mark.slow
@pytest.mark.parametrize("direction,force", [("y", 40.0), ("-y", 40.0), ("x", 25.0)])
def test_cassie_survives_push_mujoco(tmp_path, direction, force):
    summary, series = run(tmp_path, "--duration", "4", "--push", str(force), f"--push-direction={direction}",
                          "--push-at", "1.0", "--no-plot")
    assert not summary["fell"]
    assert np.abs(series["push"]).max() == pytest.approx(force)  # the push really happened
    assert summary["qp_solved_fraction"] >= 0.999


@pytest.mark.slow
@pytest.mark.parametrize("direction,force", [("y", 40.0), ("x", 25.0)])
def test_cassie_survives_push_pybullet(tmp_path, direction, force):
    summary, _ = run(tmp_path, "--backend", "pybullet", "--duration", "3", "--push", str(force),
                     "--push-direction", direction, "--push-at", "1.0", "--no-plot")
    assert not summary["fell"]


@pytest.mark.slow
def test_cassie_tracks_com_dip(tmp_path):
    summary, series = run(tmp_path, "--duration", "5.5", "--dip", "0.15", "--dip-at", "1.0")
    assert not summary["fell"]
    assert summary["max_com_tracking_error_m"] < 0.02
    assert series["com"][:, 2].min() < series["com"][0, 2] - 0.13  # it really went down
    assert drew_its_plot(tmp_path / "run", summary)  # (the figure of a run that goes to the end)


@pytest.mark.slow
def test_a_run_that_falls_still_draws_its_plot(tmp_path):
    """A 1500 N shove at 0.2 s: Cassie falls, and the folder still holds the run's own figure."""
    summary, series = run(tmp_path, "--duration", "3", "--push", "1500", "--push-at", "0.2", "--push-for", "0.3")
    assert summary["fell"] and summary["status"] == "fell" and summary["sim_time_s"] < 3.0
    assert len(series["t"]) == summary["ticks"]
    assert drew_its_plot(tmp_path / "run", summary)


@pytest.mark.slow
def test_g1_stands_5s_mujoco_same_qp(shared_run):
    _, summary, _ = shared_run("stand", "--robot", "g1", "--backend", "mujoco", "--duration", "5", "--no-plot")
    check_quiet_stance(summary)


def test_bad_arguments():
    for bad in (["--backend", "bullet"], ["--duration", "-1"]):
        res = run_script("stand", *bad)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
