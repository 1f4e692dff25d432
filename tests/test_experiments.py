"""The experiment runner (E2-E7): run lists, bad input, and one short real run."""

import json

import numpy as np
import pytest
from example_runs import run_example, run_in_process, run_script

import robots
from harness.experiments import experiment_runs
from harness.quality import QUALITY_KEYS
from walking import WalkingConfig, WalkingController

ALL = ("hlip", "adaptive-state", "adaptive-output")


def test_run_lists():
    e2 = experiment_runs("e2", ALL, [], [])
    assert [r.controller for r in e2] == list(ALL) and all("--payload" in r.args for r in e2)
    e5 = experiment_runs("e5", ("hlip",), [50.0, 100.0], [])
    assert [r.label for r in e5] == ["hlip-Fx50", "hlip-Fy50", "hlip-Fx100"]  # lateral only up to 50 N
    assert e5[1].args[0] == "--drag=0:50.0"
    # negative forces drag backward / to the right; lateral runs to 50 N either way
    e5 = experiment_runs("e5", ("adaptive-state",), [100.0, 50.0, -50.0, -75.0], [])
    assert [r.label for r in e5] == ["adaptive-state-Fx100", "adaptive-state-Fx50", "adaptive-state-Fy50",
                                     "adaptive-state-Fx-50", "adaptive-state-Fy-50", "adaptive-state-Fx-75"]
    assert [r.args[0] for r in e5][3:5] == ["--drag=-50.0:0", "--drag=0:-50.0"]
    e6 = experiment_runs("e6", ALL, [], [])
    assert sorted({r.args[1] for r in e6}) == ["-0.1", "0.1"]
    e7 = experiment_runs("e7", ALL, [], [0.1, 1.0])
    assert len(e7) == 4 and all(r.controller != "hlip" for r in e7)
    with pytest.raises(ValueError, match="unknown experiment 'e9'"):
        experiment_runs("e9", ALL, [], [])
    for k, bad in enumerate((["e9"], ["e2", "--jobs", "0"], ["e5", "--forces", "0"], ["e5", "--forces", "-1001"],
                             ["e5", "--forces", "nan"], ["e7", "--gammas", "0"])):
        # (the first in a child process, the others in this one)
        assert (run_script if k == 0 else run_in_process)("experiment", *bad).returncode == 2, bad


def test_foothold_drift():
    from harness.experiments import run_metrics
    from harness.metrics import foothold_drift

    t = np.arange(101) * 0.3
    fh = np.zeros((101, 3))
    fh[:, 1] = -0.01 * np.arange(101)  # 1 cm to the right per step
    fh[1::2, 1] += 0.3  # the other foot 0.3 m to the left
    assert foothold_drift(t, fh) == pytest.approx(0.2 / 6.0)  # steps 80 -> 100: 0.2 m in 6 s
    assert foothold_drift(t[:100], fh[:100]) is None  # no touchdown 100
    drift = run_metrics({"step_t": t, "step_foothold": fh, "step_u_cmd": np.zeros((101, 2)),
                         "step_u_actual": np.zeros((101, 2))})["drift_m_per_s"]
    assert drift == {"steps_0_80": pytest.approx(0.8 / 24.0), "steps_80_100": pytest.approx(0.2 / 6.0)}


@pytest.mark.slow
def test_short_experiment_writes_its_outputs(tmp_path):
    out = tmp_path / "e4"
    run_example("experiment", out, "e4", "--controllers", "hlip", "--duration", "3")
    for name in ("summary.json", "timeseries.npz", "plot.png", "hlip/summary.json"):
        assert (out / name).is_file()
    saved = json.loads((out / "summary.json").read_text())
    assert saved["experiment"] == "e4" and len(saved["runs"]) == 1
    assert saved["fell"] is False and saved["sim_time_s"] == pytest.approx(3.0, abs=0.01)
    assert saved["runs"][0]["args"][:2] == ["--velocity-bias", "0.4"]
    assert set(saved["runs"][0]["quality"]) == set(QUALITY_KEYS)  # each run's walking quality is carried over
    assert "drift_m_per_s" not in json.loads((out / "hlip/summary.json").read_text())  # no --drag: no drift


@pytest.mark.slow
def test_walk_with_a_drag_reports_the_drift(tmp_path):
    """walk.py --drag writes E5's drift (touchdowns 80-100): None when the walk has fewer."""
    summary = run_example("walk", tmp_path / "w", "--controller", "hlip", "--drag=-20:0", "--duration", "2.5",
                          "--no-plot")
    assert summary["drag"] == "-20:0" and "drift_m_per_s" in summary and summary["drift_m_per_s"] is None


def test_velocity_bias_reaches_the_s2s_state_only():
    robot = robots.load("cassie")
    plain = WalkingController(robot, WalkingConfig())
    biased = WalkingController(robot, WalkingConfig(s2s_velocity_bias=(0.4, -0.1)))
    v = np.zeros(robot.model.nv)
    for w in (plain, biased):
        w.cache.update(robot.q_stand, v)
    (sp, lp), (sb, lb) = plain.s2s_state(), biased.s2s_state()
    np.testing.assert_allclose(sb - sp, [0.0, 0.4], atol=1e-12)
    np.testing.assert_allclose(lb - lp, [0.0, -0.1], atol=1e-12)
    with pytest.raises(ValueError, match="swing_orientation must be 'level' or 'stance', got 'tilted'"):
        WalkingConfig(swing_orientation="tilted")
