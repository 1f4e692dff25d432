"""The TSC-QP makes Cassie (line feet, springs, closed loops) and G1 (flat feet) stand.

These run the real engines and the real QP through ``examples/stand.py`` (a child process).
"""

import numpy as np
import pytest
from example_runs import load_series, run_example, run_script


def run(tmp_path, *args):
    out = tmp_path / "run"
    summary = run_example("stand", out, *args)
    return summary, load_series(out)


def check_quiet_stance(summary):
    assert not summary["fell"]
    assert summary["max_height_error_m"] < 0.02
    assert summary["max_tilt_deg"] < 2.0
    assert summary["qp_solved_fraction"] >= 0.999


@pytest.mark.slow
def test_cassie_stands_20s_mujoco(tmp_path):
    summary, _ = run(tmp_path, "--backend", "mujoco", "--duration", "20")
    check_quiet_stance(summary)
    assert summary["sim_time_s"] == pytest.approx(20.0)


def test_cassie_stands_pybullet(tmp_path):
    summary, _ = run(tmp_path, "--backend", "pybullet", "--duration", "4")
    check_quiet_stance(summary)


@pytest.mark.slow
def test_cassie_stands_20s_pybullet(tmp_path):
    summary, _ = run(tmp_path, "--backend", "pybullet", "--duration", "20")
    check_quiet_stance(summary)


# Sideways the feet are 0.26 m apart; forward the line feet are 0.18 m long, which caps the
# push a standing Cassie can resist (static limit m g 0.09 / 0.83 = 35 N; measured 32.5 N for
# 0.5 s, see benchmarks/bench_push.py). 40 N forward needs a step, not a stance controller.
@pytest.mark.parametrize("direction,force", [("y", 40.0), ("-y", 40.0), ("x", 25.0)])
def test_cassie_survives_push_mujoco(tmp_path, direction, force):
    summary, series = run(tmp_path, "--duration", "4", "--push", str(force), f"--push-direction={direction}",
                          "--push-at", "1.0")
    assert not summary["fell"]
    assert np.abs(series["push"]).max() == pytest.approx(force)  # the push really happened
    assert summary["qp_solved_fraction"] >= 0.999


@pytest.mark.slow
@pytest.mark.parametrize("direction,force", [("y", 40.0), ("x", 25.0)])
def test_cassie_survives_push_pybullet(tmp_path, direction, force):
    summary, _ = run(tmp_path, "--backend", "pybullet", "--duration", "3", "--push", str(force),
                     "--push-direction", direction, "--push-at", "1.0")
    assert not summary["fell"]


def test_cassie_tracks_com_dip(tmp_path):
    summary, series = run(tmp_path, "--duration", "5.5", "--dip", "0.15", "--dip-at", "1.0")
    assert not summary["fell"]
    assert summary["max_com_tracking_error_m"] < 0.02
    assert series["com"][:, 2].min() < series["com"][0, 2] - 0.13  # it really went down


def test_g1_stands_10s_mujoco_same_qp(tmp_path):
    summary, _ = run(tmp_path, "--robot", "g1", "--duration", "10")
    check_quiet_stance(summary)


def test_bad_arguments():
    for bad in (["--backend", "bullet"], ["--duration", "-1"]):
        res = run_script("stand", *bad)
        assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1, res.stderr
