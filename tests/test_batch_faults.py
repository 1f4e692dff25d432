"""Faults around batches (sweep.py, experiment.py, harness.batch) and the command line:
resumes never mix results, a folder that is no batch is never taken for one, failures say so,
Ray stays on loopback and stops without losing a run, a killed batch can be run again, a
Ctrl-C while the script starts is one line, repeated warnings are rate-limited.

The scripts run for real as child processes, with runs of a fraction of a second; the slow
ones (three sweeps, a Ray instance, a killed experiment) take 60-70 s on the shared 2-core
machine (load 4).
"""

from __future__ import annotations

import fcntl
import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time

import pytest

from example_runs import run_script, script_path

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

from harness import batch, cli
from harness.results import folder_in_use

def sweep_args(controllers: tuple[str, ...] = ("hlip",), duration: str = "0.2") -> list[str]:
    """A sweep of one plant, runs of ``duration`` s (the walk's own start-up is most of its time)."""
    return ["--plants", "1", "--controllers", *controllers, "--duration", duration, "--jobs", "1", "--no-progress",
            "--no-plot"]


ONE = sweep_args()


def one_line_refusal(res: subprocess.CompletedProcess) -> str:
    """The one line of a refused command (exit status 2, no traceback)."""
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and "Traceback" not in res.stderr, (res.returncode, res.stderr)
    return lines[0]


def read_json(path) -> dict:
    with open(path) as fh:
        return json.load(fh)


def broken_cache_env(tmp_path) -> dict:
    """An environment whose model cache cannot be made: every walk run ends in ``error``."""
    (tmp_path / "cache-is-a-file").write_text("x")
    return {**os.environ, "STEPWISE_CACHE": str(tmp_path / "cache-is-a-file")}


# ---------------------------------------------------------------- the manifest


def test_manifest_differences_name_each_option():
    old = {"backend": "mujoco", "plant_scale": 1.0, "duration": 2.0, "plant_file": None}
    new = {"backend": "pybullet", "plant_scale": 3.0, "duration": 2.0, "plant_file": None}
    assert batch.manifest_differences(old, new) == ["backend: mujoco -> pybullet", "plant_scale: 1.0 -> 3.0"]
    assert batch.manifest_differences(old, dict(old)) == []
    assert batch.manifest_differences({}, {"seed": 1}) == ["seed: null -> 1"]


@pytest.mark.slow
def test_sweep_resume_with_other_run_options_is_refused_more_controllers_extend_overwrite_starts_afresh(tmp_path):
    out = str(tmp_path / "D")
    first = run_script("sweep", *ONE, "--out", out)
    assert first.returncode == 0, first.stderr[-2000:]
    report = read_json(os.path.join(out, "report.json"))
    manifest = read_json(os.path.join(out, "batch.json"))
    assert manifest["kind"] == "sweep" and manifest["options"]["backend"] == "mujoco"
    assert manifest["options"]["code_version"].startswith(batch.code_version().split("+")[0])
    # the case: other backend and plant scale into the same folder
    line = one_line_refusal(run_script("sweep", *ONE, "--backend", "pybullet", "--plant-scale", "3", "--out", out))
    assert "backend: mujoco -> pybullet" in line and "plant_scale: 1.0 -> 3.0" in line and "--overwrite" in line
    assert read_json(os.path.join(out, "report.json")) == report  # nothing touched
    assert "duration: 0.2 -> 0.3" in one_line_refusal(run_script("sweep", *sweep_args(duration="0.3"), "--out", out))
    for other, name in ((["--scenarios", "e2"], "scenarios"), (["--seed", "3"], "seed")):
        assert f"{name}: " in one_line_refusal(run_script("sweep", *ONE, *other, "--out", out)), other
    # one more controller extends the sweep: the finished run is kept, the new one runs
    mtime = os.path.getmtime(os.path.join(out, "runs", "e1-hlip-plant0", "summary.json"))
    more = run_script("sweep", *sweep_args(("hlip", "adaptive-state")), "--out", out)
    assert more.returncode == 0 and "resuming: 1 of 2 runs already finished" in more.stderr, more.stderr[-2000:]
    assert os.path.getmtime(os.path.join(out, "runs", "e1-hlip-plant0", "summary.json")) == mtime
    assert read_json(os.path.join(out, "batch.json"))["extent"]["controllers"] == ["hlip", "adaptive-state"]
    assert read_json(os.path.join(out, "report.json"))["runs_done"] == 2
    # --overwrite with other options starts afresh; every run fails here: the sweep says so (exit 1)
    res = run_script("sweep", *ONE, "--backend", "pybullet", "--overwrite", "--out", out, env=broken_cache_env(tmp_path))
    assert res.returncode == 1, res.stderr[-2000:]
    assert sorted(os.listdir(os.path.join(out, "runs"))) == ["e1-hlip-plant0"]  # the old runs are gone
    rep = read_json(os.path.join(out, "report.json"))
    assert rep["status"] == "error" and rep["runs_failed"] == 1 and "1 of 1 runs failed" in rep["message"]
    assert rep["backend"] == "pybullet" and read_json(os.path.join(out, "batch.json"))["options"]["backend"] == "pybullet"
    assert read_json(os.path.join(out, "summary.json"))["status"] == "error"
    table = res.stdout[res.stdout.index("scenario"):]
    assert " errors " in table.splitlines()[0] and table.splitlines()[1].split()[5] == "1"  # the errors column
    assert "status error: 1 of 1 runs done, 1 failed, 0 not run" in res.stdout


def test_a_folder_that_is_no_batch_is_never_taken_for_one(tmp_path):
    walk = tmp_path / "walk"  # the case: a walk result and an empty runs/
    (walk / "runs").mkdir(parents=True)
    (walk / "summary.json").write_text('{"status": "completed", "fell": false}')
    line = one_line_refusal(run_script("sweep", *ONE, "--out", str(walk)))
    assert "already holds results" in line
    assert read_json(walk / "summary.json") == {"status": "completed", "fell": False}
    stray = tmp_path / "stray"  # run folders with results but no manifest
    (stray / "runs" / "e1-hlip-plant0").mkdir(parents=True)
    (stray / "runs" / "e1-hlip-plant0" / "summary.json").write_text('{"status": "completed", "fell": false}')
    assert "no batch.json" in one_line_refusal(run_script("sweep", *ONE, "--out", str(stray)))
    other = tmp_path / "experiment"  # another kind of batch
    other.mkdir()
    (other / "batch.json").write_text(json.dumps({"kind": "experiment", "options": {}}))
    assert "experiment folder" in one_line_refusal(run_script("sweep", *ONE, "--out", str(other)))
    assert not os.path.exists(tmp_path / "runs")


def test_jobs_and_ray_addresses_are_refused_in_seconds(tmp_path):
    limit, why = cli.jobs_limit()
    assert 1 <= limit <= 4 * (os.cpu_count() or 1) and "cores" in why
    for name, args in (("sweep", ["--jobs", "100000"]), ("experiment", ["e4", "--jobs", "100000", "--duration", "1"])):
        line = one_line_refusal(run_script(name, *args, "--out", str(tmp_path / name)))
        assert "--jobs" in line and f"at most {limit}" in line
    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    start = time.monotonic()
    line = one_line_refusal(run_script("sweep", *ONE, "--ray", f"127.0.0.1:{port}", "--out", str(tmp_path / "r")))
    assert time.monotonic() - start < 15 and "no Ray cluster answers" in line
    assert not os.path.exists(tmp_path / "r")


# ---------------------------------------------------------------- Ray


def test_listening_sockets_sees_this_process():
    with socket.socket() as s:
        s.bind(("0.0.0.0", 0))
        s.listen()
        port = s.getsockname()[1]
        found = batch.listening_sockets(os.getpid())
    if found is None:
        pytest.skip("no /proc here")
    assert (os.getpid(), "0.0.0.0", port) in [(pid, ip, p) for pid, _, ip, p in found]
    assert not batch._is_loopback("0.0.0.0") and batch._is_loopback("::ffff:127.0.0.1") and batch._is_loopback("::1")


@pytest.mark.slow
def test_ray_sweep_listens_on_loopback_only_and_sigterm_keeps_every_started_run(tmp_path):
    """``--ray`` alone: every socket its processes listen on is on loopback (no dashboard);
    SIGTERM during the first run: that run's folder is complete (interrupted), the second is
    listed as not run, exit status 130."""
    pytest.importorskip("ray")
    out = tmp_path / "R"
    proc = subprocess.Popen([sys.executable, script_path("sweep"), "--plants", "1", "--controllers", "hlip",
                             "adaptive-state", "--duration", "30", "--jobs", "1", "--ray", "--no-progress",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = out / "runs" / "e1-hlip-plant0"
    deadline = time.monotonic() + 300
    while not ((first / "log.txt").is_file() and "running" in (first / "log.txt").read_text()):
        assert time.monotonic() < deadline and proc.poll() is None, proc.stderr.read() if proc.poll() else "timeout"
        time.sleep(0.2)
    sockets = batch.listening_sockets(proc.pid)
    names = {name for _, name, _, _ in sockets}
    assert {"gcs_server", "raylet"} <= names, sockets  # the instance's servers are there, and its worker
    assert any(name.startswith("ray::") for name in names), sockets
    public = [s for s in sockets if not batch._is_loopback(s[2])]
    assert not public, public
    assert all(p != 8265 for *_, p in sockets)  # no dashboard
    time.sleep(0.3)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr[-3000:]
    summary = read_json(first / "summary.json")
    assert summary["status"] == "interrupted" and summary["message"] == "SIGTERM" and summary["ticks"] > 0
    assert sorted(f for f in os.listdir(first) if not f.startswith(".")) == ["log.txt", "plot.png", "summary.json",
                                                                               "timeseries.npz"]
    rep = read_json(out / "report.json")
    assert rep["status"] == "interrupted" and rep["runs_not_run"] == 1
    assert [r["run"] for r in rep["not_run"]] == ["e1-adaptive-state-plant0"]
    assert "1 not run" in stdout


# ---------------------------------------------------------------- a killed experiment


@pytest.mark.slow
def test_rerunning_an_experiment_into_a_killed_ones_folder_works(tmp_path):
    """SIGKILL of an experiment while its first walk loads; the same command again works (or,
    while the killed one's walk still writes its folder, is refused in one line)."""
    out = str(tmp_path / "e4")
    args = ["e4", "--controllers", "hlip", "--duration", "0.3", "--out", out]
    proc = subprocess.Popen([sys.executable, script_path("experiment"), *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    lock = os.path.join(out, "hlip", ".lock")
    deadline = time.monotonic() + 300
    while not os.path.isfile(lock):  # the walk has taken its folder
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    proc.kill()  # SIGKILL: the experiment writes nothing; its walk gets SIGTERM (Linux) and writes its folder
    proc.wait(timeout=60)
    deadline = time.monotonic() + 120
    while folder_in_use(os.path.join(out, "hlip")):
        assert time.monotonic() < deadline
        time.sleep(0.1)
    killed = read_json(os.path.join(out, "hlip", "summary.json"))
    assert killed["status"] == "interrupted" and killed["message"] == "SIGTERM"
    again = run_script("experiment", *args)  # the same command: the interrupted run runs again
    assert again.returncode == 0, again.stderr[-3000:]
    summary = read_json(os.path.join(out, "summary.json"))
    assert summary["status"] in ("completed", "fell") and [r["status"] for r in summary["runs"]] in (["completed"],
                                                                                                   ["fell"])
    assert "duration: 0.3 -> 0.4" in one_line_refusal(run_script("experiment", *args[:4], "0.4", *args[5:]))
    # a run folder another process writes now (as a killed batch's walk does for a while): refused
    fd = os.open(os.path.join(out, "hlip", ".lock"), os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        line = one_line_refusal(run_script("experiment", *args, "--overwrite"))
        assert "'hlip' is being written by another process" in line
    finally:
        os.close(fd)


# ---------------------------------------------------------------- start-up and logging


def background_job_dispositions() -> None:
    """``preexec_fn``: the signal dispositions a shell without job control gives ``cmd &``
    (SIGINT and SIGQUIT ignored), set here so the child's start does not depend on how
    pytest itself was started (the test failed in a background run and passed in a terminal)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGQUIT, signal.SIG_IGN)


def foreground_dispositions() -> None:
    """``preexec_fn``: the dispositions of a command typed in a terminal (the defaults)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGQUIT, signal.SIG_DFL)


@pytest.mark.parametrize("dispositions", [background_job_dispositions, foreground_dispositions])
def test_ctrl_c_while_the_script_starts_is_one_line(tmp_path, dispositions):
    """SIGINT from the script's first line on (``harness.cli`` imported: it restores the
    default SIGINT a background job lacks; before that, about 0.1 s, Python starts and imports
    its site packages, and a Ctrl-C there is Python's), while the modules import and the
    command line is read: at most one line, no traceback, and the run does not go on as if
    nothing happened (exit 130 or SIGINT's, or 1).

    The child is started with known dispositions, and the test waits for the marker the
    child prints once ``harness.cli`` is imported (``-X importtime`` writes that module's line
    when its import has finished), so the signal lands where the test means it to."""
    for name, delay in (("walk", 0.0), ("walk", 0.05), ("stand", 0.0), ("path", 0.0), ("sweep", 0.1),
                        ("experiment", 0.0)):
        args = ["e4"] if name == "experiment" else []
        proc = subprocess.Popen([sys.executable, "-X", "importtime", script_path(name), *args, "--duration", "1",
                                 "--out", str(tmp_path / name)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, cwd=str(tmp_path), preexec_fn=dispositions)
        while not proc.stderr.readline().rstrip().endswith("| harness.cli"):
            assert proc.poll() is None
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
        lines = [ln for ln in err.strip().splitlines() if not ln.startswith("import time:")]
        assert len(lines) <= 1 and "Traceback" not in err, (name, delay, lines[-20:])
        assert proc.returncode in (-signal.SIGINT, 130, 1), (name, delay, proc.returncode)


DROPPED_INTERRUPT = """
import gc, os, signal, sys, weakref
import harness.cli  # noqa: F401  (the examples' first import)
from harness.results import RunGuard

class Thing:
    pass

thing = Thing()
# a Ctrl-C whose KeyboardInterrupt Python raises in a weakref callback, where it is dropped
ref = weakref.ref(thing, lambda r: os.kill(os.getpid(), signal.SIGINT))
del thing
gc.collect()
print("went on", flush=True)
with RunGuard():
    print("the run started", flush=True)
"""


def test_a_ctrl_c_python_drops_while_the_script_starts_still_stops_the_run(tmp_path):
    """Python raises a signal's KeyboardInterrupt in whatever bytecode runs; in a weakref
    callback (importlib's module locks have them) it is printed and dropped, and a walk then ran
    to its end with exit 0 (seen once in 40 Ctrl-Cs 0.05 s after ``harness.cli`` imported). The
    recorded signal stops the run when it takes its signals: one line, nonzero exit."""
    script = tmp_path / "dropped.py"
    script.write_text(DROPPED_INTERRUPT)
    for dispositions in (background_job_dispositions, foreground_dispositions):
        proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                              cwd=str(REPO), preexec_fn=dispositions,
                              env={**os.environ, "PYTHONPATH": str(REPO)})
        assert proc.stdout.split("\n")[0] == "went on" and "the run started" not in proc.stdout, proc.stdout
        assert proc.stderr.strip().splitlines() == ["interrupted (Ctrl-C)"], proc.stderr[-2000:]
        assert proc.returncode in (-signal.SIGINT, 130, 1), proc.returncode


def test_repeated_warnings_are_rate_limited_with_a_count():
    now = [0.0]
    repeat = cli.RepeatFilter(burst=3, every_s=10.0, clock=lambda: now[0])
    records = []

    class Keep(logging.Handler):
        def emit(self, record):
            records.append(record.getMessage())

    logger = logging.getLogger("test.repeat")
    handler = Keep()
    handler.addFilter(repeat)
    logger.addHandler(handler)
    logger.propagate = False
    try:
        for k in range(1000):  # one QP failure a tick for a second
            now[0] = k * 0.001
            logger.warning("QP failed (%s) at solve %d", "max iter", k)
        logger.warning("another message")
        assert records[:3] == [f"QP failed (max iter) at solve {k}" for k in range(3)]
        assert records[3:] == ["another message"]
        now[0] = 12.0
        logger.warning("QP failed (%s) at solve %d", "max iter", 1000)
        assert records[-1] == "QP failed (max iter) at solve 1000 [and 997 more like this since]"
        logger.warning("QP failed (%s) at solve %d", "max iter", 1001)
        repeat.flush()
        assert records[-1] == "QP failed (max iter) at solve 1001 [1 more like this held back, 1002 in all]"
    finally:
        logger.removeHandler(handler)
