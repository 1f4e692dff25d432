"""The disturbance envelope (harness.envelope, examples/envelope.py): the bisection and the
searches on a trial function of known limits (logic, no engine), the drift measure, the report,
the command line's refusals, and one short end-to-end envelope that resumes."""

import json
import math
import os

import numpy as np
import pytest
from example_runs import run_in_process, run_script

from harness import envelope as E


# ---------------------------------------------------------------------- the bisection alone


def bisect(n: int, limit: int | None) -> tuple[E.Bisection, list[int]]:
    """Run a bisection on 0..n against 'passes iff k <= limit' (None: nothing passes)."""
    b = E.Bisection(n)
    asked = []
    while (k := b.next_index()) is not None:
        assert k not in asked, f"index {k} asked twice"
        asked.append(k)
        b.record(k, limit is not None and k <= limit)
    return b, asked


@pytest.mark.parametrize("n", [1, 2, 3, 7, 60, 61])
def test_bisection_finds_every_limit_within_log2_trials(n):
    for limit in [None, *range(n + 1)]:
        b, asked = bisect(n, limit)
        assert b.result == limit, (n, limit, asked)
        assert len(asked) <= math.ceil(math.log2(n + 1)) + 1
        # the limit is bracketed by tested indices: the result passed, the next one up failed
        if limit is not None:
            assert b.tested[limit] is True
            assert b.first_failure == (None if limit == n else limit + 1)
            if limit < n:
                assert b.tested[limit + 1] is False


def test_bisection_tests_zero_only_when_nothing_above_passed():
    _, asked = bisect(60, 30)
    assert 0 not in asked
    b, asked = bisect(60, None)
    assert asked[-1] == 0 and b.result is None and b.first_failure == 0
    b, asked = bisect(60, 0)
    assert asked[-1] == 0 and b.result == 0 and b.first_failure == 1


def test_bisection_on_the_issue_grid_takes_six_trials():
    # 0..300 N to 5 N: 60 steps; the first trial is the middle, 150 N
    b = E.Bisection(E.grid_size(300, 5))
    assert b.n == 60 and b.next_index() == 30
    for limit in (0, 7, 23, 59, 60):
        assert len(bisect(60, limit)[1]) == 6


def test_bisection_and_grid_refuse_nonsense():
    with pytest.raises(ValueError):
        E.Bisection(0)
    with pytest.raises(ValueError):
        E.Bisection(5).record(6, True)
    with pytest.raises(RuntimeError):
        E.Bisection(5).result
    with pytest.raises(ValueError):
        E.grid_size(10, 20)
    assert E.grid_size(50, 25) == 2 and E.grid_size(0.4, 0.01) == 40


# ---------------------------------------------------------------------- searches on a fake trial function


def fake_drag_trials(limits: dict[float, float], log: list, fall_above: float = 40.0):
    """A trial function of known limits: in direction a the drift is 0.05 m/s up to limit(a) N
    and 0.2 m/s above, and the robot falls above limit + fall_above N."""
    def run(trials):
        out = {}
        for t in trials:
            log.append(t.name)
            drag = t.args[1] if t.args[0] == "--drag" else t.args[0].split("=")[1]
            fx, fy = (float(x) for x in drag.split(":"))
            f = math.hypot(fx, fy)
            ang = round(math.degrees(math.atan2(fy, fx)) % 360.0, 6) if f else 0.0
            lim = limits[ang] if f else 1.0
            fell = f > lim + fall_above
            out[t.name] = {"status": "fell" if fell else "completed", "fell": fell, "sim_time_s": 10.0 if fell else 35.0,
                           "out": f"/nowhere/runs/{t.name}",
                           "metrics": {"drift_m_per_s": None if fell else 0.05 if f <= lim + 1e-9 else 0.2,
                                       "drift_span": "steps 80-100"}}
        return out
    return run


def test_drag_searches_find_each_direction_limit_and_share_the_zero_trial():
    limits = {0.0: 57.0, 90.0: 21.0, 180.0: 3.0, 270.0: 300.0}  # N: forward, left, back, right
    searches = [E.DragSearch(a, 300, 5) for a in limits]
    log = []
    records = E.run_searches(searches, fake_drag_trials(limits, log))
    env = E.envelope_json({"controller": "fake", "backend": "none", "code_version": "x"}, searches, None, records,
                          root="/nowhere")
    got = {d["angle_deg"]: d for d in env["directions"]}
    assert got[0.0]["force_n"] == 55.0 and got[0.0]["limit_force_n"] == 60.0
    assert got[90.0]["force_n"] == 20.0 and got[90.0]["limit_reason"] == "drift"
    assert got[180.0]["force_n"] == 0.0 and got[180.0]["survived"] and got[180.0]["limit_force_n"] == 5.0
    assert got[270.0]["force_n"] == 300.0 and got[270.0]["limit_force_n"] is None
    for d in env["directions"]:
        assert d["complete"] and not d["fell"]
        assert d["drift_m_per_s"] <= 0.10 + 1e-12
        assert d["trials"] == len(d["runs"]) <= 7
        assert d["runs"][0]["force_n"] == 150.0  # the first trial halves the range
        assert d["runs"][0]["run"].startswith("runs/")  # relative to the envelope's folder
    assert got[0.0]["runs"][0]["reason"] == "fell"  # 150 N > 57 + 40: a fall
    assert len(log) == len(set(log)), "a trial ran twice"
    # the 0 N trial is one run for every direction that needs it (here: only 'back')
    assert log.count("F0") == 1


def test_a_search_stops_on_an_unfinished_trial_and_resumes_from_the_records():
    limits = {0.0: 57.0}
    calls = []
    real = fake_drag_trials(limits, calls)

    def crashing(trials):
        got = real(trials)
        if len(calls) == 3:  # the third trial dies (a crashed run, or a stop)
            got[trials[0].name] = {"status": "error", "message": "exit 1", "fell": False}
        return got

    s = E.DragSearch(0.0, 300, 5)
    records = E.run_searches([s], crashing)
    assert not s.bisection.done and len(s.trials) == 2
    entry = E.search_entry(s, records)
    assert not entry["complete"]
    # a resume: the finished trials come back from their folders (here: the same records), the
    # error is run again, and the search ends where an uninterrupted one does
    kept = {k: v for k, v in records.items() if v["status"] != "error"}
    again = []
    fresh = fake_drag_trials(limits, again)

    def resumed(trials):
        return {t.name: kept[t.name] if t.name in kept else fresh([t])[t.name] for t in trials}

    s2 = E.DragSearch(0.0, 300, 5)
    E.run_searches([s2], resumed)
    ref = E.DragSearch(0.0, 300, 5)
    E.run_searches([ref], fake_drag_trials(limits, []))
    assert s2.bisection.result == ref.bisection.result == 11  # 55 N
    assert [t.name for _, t in s2.trials] == [t.name for _, t in ref.trials]
    assert len(again) == len(ref.trials) - 2  # the two finished trials were not run again


def test_drag_trials_point_the_drag_along_their_direction():
    s = E.DragSearch(90.0, 300, 5)
    t = s.trial(30)
    assert t.name == "a090.0-F150" and "--drag=0:150" in t.args and "0:0:30" in t.args
    t = E.DragSearch(225.0, 300, 5).trial(2)
    fx, fy = (float(x) for x in t.args[0].split("=")[1].split(":"))
    assert fx == pytest.approx(-10 / math.sqrt(2), abs=1e-5) and fy == pytest.approx(-10 / math.sqrt(2), abs=1e-5)
    assert E.DragSearch(45.0, 300, 5).trial(0) == E.DragSearch(135.0, 300, 5).trial(0)  # 0 N: one run


def fake_slope_record(slope: float, limits: dict[tuple[float, int], float]) -> dict:
    """E6-like record: per plateau a speed error of 0.05 m/s up to limit(speed, sign), 0.2 above;
    the robot falls on the 1.0 m/s plateau beyond its limit + 0.05 rad."""
    sign = 1 if slope >= 0 else -1
    plateaus, fell, t_end = [], False, 40.0
    for i, v in enumerate((0.0, 0.5, 1.0)):
        end = 10.0 * (i + 1) + 0.3
        lim = limits.get((v, sign), 1.0)
        err = 0.05 if abs(slope) <= lim + 1e-9 else 0.2
        if v == 1.0 and abs(slope) > lim + 0.05:
            fell, t_end = True, end - 5.0
            plateaus.append({"commanded": [v, 0.0], "measured": None, "error": None, "window_s": [end - 3, end]})
            continue
        plateaus.append({"commanded": [v, 0.0], "measured": [v + err, 0.0], "error": [err, 0.0],
                         "window_s": [end - 3, end]})
    return {"status": "fell" if fell else "completed", "fell": fell, "sim_time_s": t_end, "plateaus": plateaus}


def test_slope_searches_judge_their_own_plateau_and_share_runs():
    limits = {(0.5, 1): 0.23, (0.5, -1): 0.17, (1.0, 1): 0.08, (1.0, -1): 0.05}
    searches = [E.SlopeSearch(v, sign, 0.4, 0.01, (0.5, 1.0)) for v in (0.5, 1.0) for sign in (1, -1)]
    log = []

    def run(trials):
        log.extend(t.name for t in trials)
        return {t.name: fake_slope_record(float(t.args[0].split("=")[1]), limits) for t in trials}

    records = E.run_searches(searches, run)
    env = E.envelope_json({}, [], searches, records)
    got = {(s["speed_m_per_s"], s["direction"]): s for s in env["slopes"]}
    assert got[(0.5, "downhill")]["slope_rad"] == pytest.approx(0.23)
    assert got[(0.5, "uphill")]["slope_rad"] == pytest.approx(-0.17)
    assert got[(1.0, "downhill")]["slope_rad"] == pytest.approx(0.08)
    assert got[(1.0, "uphill")]["slope_rad"] == pytest.approx(-0.05)
    assert len(log) == len(set(log))
    # both speeds' first trial is the same run (0.2 rad each way)
    assert log[:2] == ["slope+0.2", "slope-0.2"]
    assert searches[0].trial(20).args[-1] == "0:0:10,0.5:0:10,1:0:10"
    # a fall on the 1.0 m/s plateau does not fail the 0.5 m/s search of the same run
    rec = fake_slope_record(0.2, limits)
    assert rec["fell"]
    assert searches[0].judge(rec).passed and not searches[2].judge(rec).passed


# ---------------------------------------------------------------------- what a trial measured


def test_drift_over_steps_80_to_100_and_over_the_last_fifth_of_a_short_run():
    t = np.arange(120) * 0.4
    fh = np.zeros((120, 3))
    fh[:, 0] = 0.05 * t  # drifting forward at 0.05 m/s
    fh[80:, 1] = 0.3 * (t[80:] - t[80])  # and sideways at 0.3 m/s from step 80
    d, span = E.drift(t, fh)
    assert span == "steps 80-100" and d == pytest.approx(math.hypot(0.05, 0.3))
    d, span = E.drift(t[:11], fh[:11])
    assert span == "steps 8-10" and d == pytest.approx(0.05)
    # a short run: same foot at both ends, so the step width (alternating +-0.1 m) is no drift
    fh[:, 1] = 0.1 * (-1.0) ** np.arange(120)
    for n in (3, 5, 6, 30):
        d, span = E.drift(t[:n], fh[:n])
        a, b = (int(x) for x in span.split()[1].split("-"))
        assert b == n - 1 and (b - a) % 2 == 0 and d == pytest.approx(0.05), (n, span)
    assert E.drift(t[:2], fh[:2])[0] is None


def test_trial_metrics_read_walks_drift_when_reported_else_compute_it(tmp_path):
    t = np.arange(101) * 0.35
    fh = np.zeros((101, 3))
    fh[:, 0] = 0.02 * t
    np.savez(tmp_path / "timeseries.npz", step_t=t, step_foothold=fh)
    m = E.trial_metrics({"out": str(tmp_path)})
    assert m["drift_m_per_s"] == pytest.approx(0.02) and m["drift_span"] == "steps 80-100"
    m = E.trial_metrics({"out": str(tmp_path), "drift_m_per_s": 0.07})
    assert m["drift_m_per_s"] == 0.07 and m["drift_span"] == "summary.json"
    m = E.trial_metrics({"out": str(tmp_path), "drift_m_per_s": {"steps_80_100": 0.04}})
    assert m["drift_m_per_s"] == 0.04
    assert E.trial_metrics({"out": str(tmp_path / "none")})["drift_m_per_s"] is None


def test_polar_and_compare_plots_are_written(tmp_path):
    limits = {0.0: 57.0, 90.0: 21.0, 180.0: 3.0, 270.0: 80.0}
    searches = [E.DragSearch(a, 300, 5) for a in limits]
    records = E.run_searches(searches, fake_drag_trials(limits, []))
    env = E.envelope_json({"controller": "fake", "backend": "none", "code_version": "x"}, searches, None, records)
    E.polar_plot(env, str(tmp_path / "envelope.png"))
    (tmp_path / "a").mkdir()
    with open(tmp_path / "a" / "envelope.json", "w") as fh:
        json.dump(env, fh)
    E.compare_plot([E.read_envelope(str(tmp_path / "a")), {**env, "controller": "other"}], str(tmp_path / "c.png"))
    assert os.path.getsize(tmp_path / "envelope.png") > 1000 and os.path.getsize(tmp_path / "c.png") > 1000
    with pytest.raises(ValueError, match="no envelope.json"):
        E.read_envelope(str(tmp_path / "missing"))


# ---------------------------------------------------------------------- the command line


@pytest.mark.parametrize("args, says", [
    (["--max-force", "-5"], "--max-force"),
    (["--tolerance", "400"], "--tolerance 400 N exceeds --max-force 300 N"),
    (["--directions", "2.5"], "--directions: must be a whole number"),
    (["--directions", "0"], "--directions"),
    (["--controller", "pid"], "--controller"),
    (["--max-slope", "0.6"], "--max-slope"),
    (["--speeds", "0.5", "0.5"], "--speeds repeats"),
    (["--viz"], "--viz is not available"),
    (["--compare", "/nonexistent-envelope-dir"], "--compare needs --out"),
])
def test_bad_input_is_one_line_exit_2_before_any_folder(tmp_path, args, says):
    out = tmp_path / "env"
    run = run_script if args == ["--max-force", "-5"] else run_in_process  # (one in a child, the others here)
    res = run("envelope", *args, *([] if "--compare" in args else ["--out", str(out)]))
    assert res.returncode == 2, res.stderr
    assert says in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert not out.exists()


def test_compare_of_a_folder_without_envelope_is_refused(tmp_path):
    res = run_script("envelope", "--compare", str(tmp_path), "--out", str(tmp_path / "fig"), timeout=60)
    assert res.returncode == 2 and "no envelope.json" in res.stderr and len(res.stderr.strip().splitlines()) == 1


TINY = ["--controller", "hlip", "--directions", "2", "--max-force", "50", "--tolerance", "25", "--duration", "3",
        "--jobs", "1", "--no-progress"]


@pytest.mark.slow
def test_tiny_envelope_end_to_end_resumes_and_refuses_other_options(tmp_path):
    out = str(tmp_path / "env")
    res = run_script("envelope", *TINY, "--out", out)
    assert res.returncode == 0, res.stderr[-3000:]
    with open(os.path.join(out, "envelope.json")) as fh:
        env = json.load(fh)
    assert env["controller"] == "hlip" and env["backend"] == "mujoco" and env["code_version"]
    assert [d["angle_deg"] for d in env["directions"]] == [0.0, 180.0]
    for d in env["directions"]:
        assert set(d) >= {"angle_deg", "force_n", "drift_m_per_s", "fell", "runs"}
        assert d["complete"] and d["force_n"] in (0.0, 25.0, 50.0)
        assert 1 <= len(d["runs"]) <= 3
        for r in d["runs"]:  # each trial is an ordinary walk.py folder
            run = os.path.join(out, r["run"])
            for f in ("summary.json", "timeseries.npz", "plot.png"):
                assert os.path.isfile(os.path.join(run, f)), (run, f)
            with open(os.path.join(run, "summary.json")) as fh:
                s = json.load(fh)
            assert s["controller"] == "hlip" and s["status"] in ("completed", "fell")
            assert r["passed"] == (not s["fell"] and r["drift_m_per_s"] is not None and r["drift_m_per_s"] <= 0.10)
        if d["force_n"] > 0:
            assert d["drift_m_per_s"] <= 0.10 and not d["fell"]
    for f in ("envelope.png", "summary.json", "timeseries.npz", "plot.png", "batch.json"):
        assert os.path.isfile(os.path.join(out, f)), f
    with open(os.path.join(out, "summary.json")) as fh:
        summary = json.load(fh)
    for k in ("status", "fell", "sim_time_s", "wall_time_s", "realtime_factor", "ticks", "qp_failures"):
        assert k in summary
    assert summary["status"] == "completed" and summary["trials"] == env["trials"]
    # resumed: the same command reuses every finished trial (none re-run) and gives the same envelope
    first = os.path.join(out, env["directions"][0]["runs"][0]["run"], "summary.json")
    mtime = os.path.getmtime(first)
    res = run_script("envelope", *TINY, "--out", out)
    assert res.returncode == 0, res.stderr[-3000:]
    assert os.path.getmtime(first) == mtime
    with open(os.path.join(out, "envelope.json")) as fh:
        again = json.load(fh)
    assert [(d["force_n"], d["drift_m_per_s"]) for d in again["directions"]] == \
        [(d["force_n"], d["drift_m_per_s"]) for d in env["directions"]]
    # other run-shaping options into the same folder: refused in one line, nothing run
    res = run_script("envelope", *[a if a != "25" else "10" for a in TINY], "--out", out, timeout=60)
    assert res.returncode == 2 and "tolerance" in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert os.path.getmtime(first) == mtime
