"""No command deletes what it did not write (issue #36): ``--overwrite`` removes only what a
manifest of ours lists, a run and a batch never share a folder, a resume re-checks every run
folder it keeps, replay lines are shell-quoted, a batch stopped by any number of signals
reports each started run, MuJoCo writes no MUJOCO_LOG.TXT, and a signal is honoured from a
script's first line whatever its parent's dispositions (issue #39).

Folder rules are tested in process through ``harness.results.run_dir`` and
``harness.batch.open_batch``; batch stopping with the stand-in run script
(tests/standin_run.py, tests/standin_batch.py: a second a run, no simulation); a few real
scripts as child processes for the one-line / exit-2 contract.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
import zipfile
from argparse import Namespace

import numpy as np
import pytest

from example_runs import REPO, run_script, script_path

from harness import batch, cli, results, signals

HERE = os.path.dirname(os.path.abspath(__file__))


def one_line_refusal(res: subprocess.CompletedProcess) -> str:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "Traceback" not in res.stderr, (res.returncode, res.stderr)
    return lines[0]


def refused(capsys, call, *args, **kwargs) -> str:
    """The one ``error:`` line of an in-process refusal (SystemExit 2)."""
    with pytest.raises(SystemExit) as exc:
        call(*args, **kwargs)
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1, (exc.value.code, err)
    return err[0]


def write_run(folder, status: str = "completed", argv=None, lock: bool = True) -> None:
    """A run folder as a run of ours leaves it (its lock, its three result files)."""
    os.makedirs(folder, exist_ok=True)
    if lock:
        open(os.path.join(folder, ".lock"), "w").close()
    np.savez_compressed(os.path.join(folder, "timeseries.npz"), t=np.arange(3.0), q=np.zeros((3, 2)))
    with open(os.path.join(folder, "plot.png"), "wb") as fh:
        fh.write(b"\x89PNG not really")
    summary = {"status": status, "fell": False, "sim_time_s": 0.1, "wall_time_s": 0.1, "realtime_factor": 1.0,
               "ticks": 3, "qp_failures": 0, **({"argv": argv} if argv is not None else {})}
    with open(os.path.join(folder, "summary.json"), "w") as fh:
        json.dump(summary, fh)


def batch_args(out, overwrite=False, example="sweep") -> Namespace:
    return Namespace(out=str(out), overwrite=overwrite, example=example)


def open_and_release(*args, **kwargs) -> str:
    out = batch.open_batch(*args, **kwargs)
    results.release_folder(out)
    return out


# ---------------------------------------------------------------- --overwrite: only what a manifest lists


def test_overwrite_never_removes_a_runs_tree_without_a_manifest(tmp_path, capsys):
    """Issue #36 item 1: a folder holding runs/ (the examples' default folder, earlier results)
    but no batch.json is refused with and without --overwrite, and nothing in it is touched."""
    root = tmp_path / "project"
    write_run(root / "runs" / "walk-20261224-120000")
    before = sorted(str(p) for p in root.rglob("*"))  # (taking the folder adds only its .lock)
    for overwrite in (False, True):
        line = refused(capsys, batch.open_batch, batch_args(root, overwrite), "sweep", {"x": 1})
        assert "no batch.json" in line and "runs" in line, line
    # experiment eN: run folders named like its run labels, no manifest
    exp = tmp_path / "exp"
    write_run(exp / "hlip")
    line = refused(capsys, batch.open_batch, batch_args(exp, True, "experiment"), "experiment", {"x": 1},
                   owned=["hlip"], extra=())
    assert "no batch.json" in line
    # experiment all: runs/ and figures/
    paper = tmp_path / "paper"
    write_run(paper / "runs" / "mujoco" / "seed0" / "e2-hlip")
    (paper / "figures").mkdir()
    (paper / "figures" / "e2.png").write_bytes(b"png")
    refused(capsys, batch.open_batch, batch_args(paper, True, "experiment"), "paper", {},
            extra=("report.json", "report.md", "figures"))
    assert sorted(str(p) for p in root.rglob("*") if p.name != ".lock" or p.parent != root) == before
    assert (exp / "hlip" / "summary.json").is_file() and (paper / "figures" / "e2.png").is_file()
    assert (paper / "runs" / "mujoco" / "seed0" / "e2-hlip" / "summary.json").is_file()


def test_overwrite_of_a_batch_removes_only_the_runs_and_files_its_manifest_lists(tmp_path, capsys):
    out = tmp_path / "S"
    open_and_release(batch_args(out), "sweep", {"backend": "mujoco"})
    spec = batch.RunSpec("walk", ("--seed", "0"), str(out / "runs" / "e1-hlip-plant0"))
    write_run(spec.out)
    batch.register_runs([spec])
    assert batch.read_manifest(str(out))["runs"] == ["runs/e1-hlip-plant0"]
    write_run(out)  # the batch's own summary, series, plot
    (out / "report.json").write_text("{}")
    # what the batch did not write: a walk result in runs/, a note in its run folder, a file beside
    write_run(out / "runs" / "walk-mine")
    (out / "runs" / "e1-hlip-plant0" / "my-notes.txt").write_text("keep")
    (out / "notes.txt").write_text("keep")
    # a forged manifest entry pointing outside is never followed
    m = batch.read_manifest(str(out))
    m["runs"] += ["../outside", "/etc", "runs/../../outside"]
    results.write_json(str(out / "batch.json"), m)
    write_run(tmp_path / "outside")
    line = refused(capsys, batch.open_batch, batch_args(out), "sweep", {"backend": "pybullet"})
    assert "backend: mujoco -> pybullet" in line
    open_and_release(batch_args(out, overwrite=True), "sweep", {"backend": "pybullet"})
    assert (out / "runs" / "walk-mine" / "summary.json").is_file()  # not the batch's: kept
    assert (out / "notes.txt").read_text() == "keep"
    assert (tmp_path / "outside" / "summary.json").is_file()
    left = sorted(os.listdir(out / "runs" / "e1-hlip-plant0"))
    assert left == ["my-notes.txt"]  # the run's own files are gone, the note stays
    assert not (out / "summary.json").exists() and not (out / "report.json").exists()
    m = batch.read_manifest(str(out))
    assert m["options"] == {"backend": "pybullet"} and m["runs"] == []


def test_an_old_manifest_without_its_run_list_is_refused_for_overwrite(tmp_path, capsys):
    out = tmp_path / "old"
    write_run(out / "runs" / "e1-hlip-plant0")
    out.joinpath("batch.json").write_text(json.dumps({"kind": "sweep", "options": {"a": 1}}))
    line = refused(capsys, batch.open_batch, batch_args(out, True), "sweep", {"a": 2})
    assert "lists no run folders" in line
    assert (out / "runs" / "e1-hlip-plant0" / "summary.json").is_file()


def test_a_run_and_a_batch_never_share_a_folder(tmp_path, capsys):
    """Issue #36 item 2: a walk with --overwrite into a sweep's folder is refused (it would
    replace the sweep's summary and be resumed over); a sweep into a walk's folder too."""
    out = tmp_path / "S"
    open_and_release(batch_args(out), "sweep", {"a": 1})
    write_run(out)
    for overwrite in (False, True):
        line = refused(capsys, results.run_dir, Namespace(out=str(out), example="walk", overwrite=overwrite))
        assert "batch folder" in line and "batch.json" in line
    assert json.loads((out / "summary.json").read_text())["status"] == "completed"
    walk = tmp_path / "W"
    write_run(walk)
    for overwrite in (False, True):
        line = refused(capsys, batch.open_batch, batch_args(walk, overwrite), "sweep", {"a": 1})
        assert "already holds results" in line and "no batch.json" in line
    assert (walk / "summary.json").is_file() and not (walk / "batch.json").exists()


def test_run_overwrite_removes_its_own_three_files_only_where_a_run_of_ours_wrote_them(tmp_path, capsys):
    out = tmp_path / "run"
    write_run(out)
    (out / "mine.txt").write_text("keep")
    assert results.run_dir(Namespace(out=str(out), example="walk", overwrite=True)) == str(out)
    results.release_folder(str(out))
    assert sorted(os.listdir(out)) == [".lock", "mine.txt"]
    foreign = tmp_path / "foreign"  # files named like results, but nothing says a run of ours wrote them
    foreign.mkdir()
    (foreign / "plot.png").write_text("someone's picture")
    (foreign / "summary.json").write_text('{"my": "data"}')
    line = refused(capsys, results.run_dir, Namespace(out=str(foreign), example="walk", overwrite=True))
    assert "no run of ours wrote" in line
    assert (foreign / "plot.png").read_text() == "someone's picture"
    line = refused(capsys, results.run_dir, Namespace(out="", example="walk", overwrite=False))
    assert "--out ''" in line


# ---------------------------------------------------------------- a resume re-checks what it keeps


def test_a_resume_keeps_only_whole_finished_runs_started_with_the_same_options(tmp_path):
    """Issue #36 item 9: a truncated npz, a summary.json that is not JSON, one with only a
    status, a run started with other options: each is run again, named in one line."""
    argv = ("--seed", "0", "--duration", "1")
    specs = {name: batch.RunSpec("walk", argv, str(tmp_path / name))
             for name in ("good", "truncated", "not-json", "status-only", "other-options", "list", "missing")}
    for name in specs:
        if name != "missing":
            write_run(specs[name].out, argv=[*argv, "--out", specs[name].out, "--overwrite"])
    npz = os.path.join(specs["truncated"].out, "timeseries.npz")
    with open(npz, "rb") as fh:
        data = fh.read()
    with open(npz, "wb") as fh:
        fh.write(data[:len(data) // 2])
    with open(os.path.join(specs["not-json"].out, "summary.json"), "w") as fh:
        fh.write('{"status": "completed", "fell": fal')
    with open(os.path.join(specs["status-only"].out, "summary.json"), "w") as fh:
        fh.write('{"status": "completed"}')
    with open(os.path.join(specs["list"].out, "summary.json"), "w") as fh:
        fh.write('["completed"]')
    write_run(specs["other-options"].out, argv=["--seed", "5", "--duration", "1"])
    done, rerun = batch.finished_runs(list(specs.values()))
    assert list(done) == [specs["good"].out]
    why = dict(r.split(": ", 1) for r in rerun)
    assert set(why) == {"truncated", "not-json", "status-only", "other-options", "list"}
    assert "timeseries.npz" in why["truncated"] and "no JSON object" in why["not-json"]
    assert "lacks" in why["status-only"] and "other options" in why["other-options"]
    line = batch.resume_line(len(done), len(specs), rerun)
    assert "\n" not in line and line.startswith("resuming: 1 of 7 runs already finished, 6 to run")
    assert results.finished_summary(specs["status-only"].out) is None


# ---------------------------------------------------------------- replay lines are shell-quoted


def test_replay_commands_are_shell_quoted(tmp_path):
    """Issue #36 item 3: a plant file named ``p$(touch PWNED).xml`` stays a name when the
    printed replay line is pasted into a shell."""
    evil = str(tmp_path / "p$(touch PWNED).xml")
    spec = batch.RunSpec("walk", ("--plant", evil, "--plant-map", "m a p.toml"), str(tmp_path / "r"))
    line = spec.command()
    assert shlex.split(line) == ["python", "examples/walk.py", "--plant", evil, "--plant-map", "m a p.toml"]
    res = subprocess.run(["sh", "-c", f"set -- {line}; printf '%s\\n' \"$@\""], capture_output=True, text=True,
                         cwd=str(tmp_path))
    assert res.stdout.splitlines()[3] == evil and not (tmp_path / "PWNED").exists()


# ---------------------------------------------------------------- signals: one policy


def test_a_stop_after_the_loop_still_ends_the_run_interrupted(tmp_path):
    """Issue #39: a SIGINT logged after the loop's last check is acted on (status
    ``interrupted``, exit 130), in RunGuard and while the results are written."""
    try:
        with results.RunGuard() as guard:
            guard.running()
            signals.request_stop(signal.SIGINT)  # (what the handler does when the signal lands now)
        assert guard.status == "interrupted" and guard.message == "SIGINT"
        assert results.exit_status({"status": "completed"}) == 130
        out = str(tmp_path / "run")
        os.makedirs(out)
        from harness.recorder import TimeSeries

        series = TimeSeries()
        series.add(t=0.0)
        summary = results.finish(out, {"fell": False, "status": "completed", "sim_time_s": 0.0, "wall_time_s": 0.0,
                                       "realtime_factor": 0.0, "ticks": 1, "qp_failures": 0}, series,
                                 lambda arrays, path: open(path, "wb").write(b"png"))
        assert summary["status"] == "interrupted" and results.exit_status(summary) == 130
    finally:
        signals.clear()
    assert results.exit_status({"status": "completed"}) == 0


def test_ignored_dispositions_are_restored_at_the_first_import():
    """What a shell without job control gives ``cmd &``: SIGINT ignored; importing
    harness.cli (every script's first import) gives Python's KeyboardInterrupt back."""
    code = ("import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
            "import harness.cli\n"
            "print(signal.getsignal(signal.SIGINT) is signal.default_int_handler, "
            "signal.getsignal(signal.SIGTERM) is signal.SIG_DFL)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert res.stdout.split() == ["True", "True"], res.stderr


def ignore_sigint() -> None:  # preexec_fn: the dispositions of a background job (known, not inherited)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGQUIT, signal.SIG_IGN)


def test_sigint_is_honoured_by_a_run_started_with_sigint_ignored(tmp_path):
    """The stand-in run started as ``cmd &`` starts it (SIGINT ignored): a SIGINT after its
    ``running`` marker stops it, ``interrupted``, exit 130."""
    out = tmp_path / "r"
    proc = subprocess.Popen([sys.executable, os.path.join(HERE, "standin_run.py"), "--duration", "30", "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=ignore_sigint, cwd=REPO)
    assert proc.stdout.readline().startswith("running standin"), proc.stderr.read() if proc.poll() else ""
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    summary = json.loads((out / "summary.json").read_text())
    assert proc.returncode == 130 and summary["status"] == "interrupted" and summary["message"] == "SIGINT", err
    assert summary["ticks"] < 3000


@pytest.mark.parametrize("jobs, signals_sent", [(2, 3), (1, 2)])
def test_a_batch_stopped_by_many_signals_reports_each_started_run(tmp_path, jobs, signals_sent):
    """Issue #36 item 4: a second (and third) Ctrl-C while a batch waits for its running runs
    to write their folders does not cut the wait short: every started run is ``interrupted``
    (its folder whole), the runs never started ``not run``; exit 130."""
    out = tmp_path / "B"
    proc = subprocess.Popen([sys.executable, os.path.join(HERE, "standin_batch.py"), str(out), str(jobs), "3", "30"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO,
                            preexec_fn=ignore_sigint)
    assert proc.stdout.readline().strip() == "batch running", proc.stderr.read() if proc.poll() else ""
    logs = [out / "runs" / f"run{k}" / "log.txt" for k in range(jobs)]
    deadline = time.monotonic() + 120
    while not all(p.is_file() and "running standin" in p.read_text() for p in logs):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    for _ in range(signals_sent):
        proc.send_signal(signal.SIGINT)
        time.sleep(0.02)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in err, err[-3000:]
    rec = json.loads((out / "records.json").read_text())
    statuses = [r["status"] for r in rec["runs"]]
    assert statuses[:jobs] == ["interrupted"] * jobs and statuses[jobs:] == ["not run"] * (3 - jobs), statuses
    for k in range(jobs):
        summary, why = results.check_finished(str(out / "runs" / f"run{k}"))
        assert why == "status interrupted"  # whole, and not taken for finished by a resume


# ---------------------------------------------------------------- inputs checked before anything is made


def test_counts_are_bounded_by_what_the_machine_holds():
    limit, why = cli.runs_limit()
    assert 1 <= limit <= cli.MAX_RUNS and why
    p = cli.ArgumentParser(prog="x")
    cli.check_run_count(p, limit, "--plants")
    with pytest.raises(SystemExit):
        cli.check_run_count(p, 4_000_000_000 * 3, "--plants")


@pytest.mark.parametrize("name, text", [
    ("laughs", '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">' +
     "".join(f'<!ENTITY {chr(98 + i)} "{("&" + chr(97 + i) + ";") * 10}">' for i in range(9)) + "]><robot>&j;</robot>"),
    ("external", '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot>&x;</robot>'),
    ("not-xml", "this is not XML"),
])
def test_a_robot_spec_whose_urdf_does_not_read_is_one_line(tmp_path, capsys, name, text):
    """Issue #36 item 7 (in process: harness.cli.robot_description, what walk.py and stand.py call)."""
    from test_faults import not_xml_spec

    spec = not_xml_spec(tmp_path)
    (tmp_path / "not-xml.urdf").write_text(text)
    line = refused(capsys, cli.robot_description, spec, cli.ArgumentParser(prog="examples/walk.py"))
    assert "--robot" in line and "not-xml.urdf" in line, line


def test_a_forged_npz_header_is_refused_without_allocating(tmp_path):
    """Issue #36 item 12: a header claiming (10^12, 31) float64 in a few bytes."""
    from viz.replay import load_series

    path = tmp_path / "timeseries.npz"
    np.savez(path, t=np.arange(3.0), q=np.zeros((3, 31)))
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    members["q.npy"] = members["q.npy"].replace(b"(3, 31)", b"(1000000000000, 31)")
    with zipfile.ZipFile(path, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    with pytest.raises(ValueError, match="forged header"):
        load_series(str(path))
    res = run_script("replay", str(path), "--viz", "tcp://127.0.0.1:1")
    assert "q.npy" in one_line_refusal(res)


def test_mujoco_writes_no_log_file_into_the_working_folder(tmp_path, monkeypatch, caplog):
    mujoco = pytest.importorskip("mujoco")
    monkeypatch.chdir(tmp_path)
    results.route_engine_warnings()
    m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size=".1"/></body></worldbody>'
                                       "</mujoco>")
    d = mujoco.MjData(m)
    d.qvel[:] = np.nan
    with caplog.at_level("WARNING"):
        mujoco.mj_step(m, d)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert any("MuJoCo: Nan, Inf or huge value" in r.getMessage() for r in caplog.records)


def test_a_ray_address_that_is_no_ray_cluster_is_refused_before_any_folder(tmp_path):
    """Issue #36 item 8: a port that answers TCP (this test's listener) but is no Ray."""
    pytest.importorskip("ray")
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    srv.settimeout(0.5)
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            try:
                conn, _ = srv.accept()
                conn.close()
            except OSError:
                continue

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        port = srv.getsockname()[1]
        for name, args in (("sweep", ["--plants", "1", "--duration", "0.2"]), ("experiment", ["all", "--quick"])):
            res = run_script(name, *args, "--ray", f"127.0.0.1:{port}", "--out", str(tmp_path / name), timeout=300)
            assert f"127.0.0.1:{port}" in one_line_refusal(res)
            assert not (tmp_path / name).exists()
    finally:
        stop.set()
        thread.join(timeout=5)
        srv.close()


def test_a_plant_map_that_does_not_fit_is_refused_before_any_run_folder(tmp_path, cassie):
    """Issue #36 item 6: the fit check runs before the run folder (one line, exit 2)."""
    from test_user_plant import plant_joint, write_user_plant

    plant, plant_map = write_user_plant(cassie, tmp_path)
    text = open(plant_map).read()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(f'plant = "{plant_joint("left-knee-op")}", sign = 1',
                                f'plant = "{plant_joint("left-knee-op")}", sign = -1'))
    res = run_script("walk", "--plant", plant, "--plant-map", str(bad), "--duration", "1", "--out",
                     str(tmp_path / "w"))
    line = one_line_refusal(res)
    assert "does not fit" in line and "left-knee-op" in line and "plant.py check" in line
    assert not (tmp_path / "w").exists()


@pytest.mark.slow
def test_a_sweep_stopped_by_two_ctrl_c_reports_its_running_run(tmp_path):
    """Issue #36 item 4 with the real sweep.py and walk, through the ``--jobs 2`` pool (its
    threads; one run, so one simulation at a time on this shared machine): two SIGINTs (a
    second Ctrl-C, or ``timeout`` sending to the process and its group) once the walk runs;
    the top summary counts the run, ``interrupted`` with its folder whole, never ``not run``."""
    out = tmp_path / "S"
    proc = subprocess.Popen([sys.executable, script_path("sweep"), "--plants", "1", "--controllers", "hlip",
                             "--duration", "30", "--jobs", "2", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ignore_sigint)
    log = out / "runs" / "e1-hlip-plant0" / "log.txt"
    deadline = time.monotonic() + 600
    while not (log.is_file() and "running" in log.read_text()):
        assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read() if proc.poll() else "timeout"
        time.sleep(0.2)
    # a few hundred ticks (the note comes before the first tick: a SIGINT landing on that tick
    # left ticks 0 once in a full run under load, 2026-12-25)
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and summary["runs"] == 1 and summary["runs_done"] == 1
    assert summary["runs_not_run"] == 0 and summary["ticks"] > 0
    report = json.loads((out / "report.json").read_text())
    assert report["not_run"] == []
    run = json.loads((log.parent / "summary.json").read_text())
    assert run["status"] == "interrupted" and run["ticks"] > 0
    assert results.check_finished(str(log.parent))[1] == "status interrupted"
