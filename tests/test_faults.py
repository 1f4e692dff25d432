"""Faults around the control stack: every run ends with a complete result folder, nothing is
overwritten silently, the model cache repairs itself, bad input is one line and exit status 2.

The scripts run for real as child processes (with a fault injected into the controller, the
engine or the model loading by a few lines run before the script), with short runs.
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from argparse import Namespace

import numpy as np
import pytest

import example_runs
from example_runs import EXAMPLES, REPO, script_path

from harness import cli, recorder, results


def script(name: str, *args: str, cwd: str, env: dict | None = None, **popen) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, script_path(name), *args], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


def wait_for_line(proc: subprocess.Popen, prefix: str, limit_s: float = 600.0) -> str:
    """Read the process's stdout until a line starts with ``prefix`` (the run's loop started)."""
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line.startswith(prefix):
            return line
        if not line and proc.poll() is not None:
            break
    raise AssertionError(f"no line {prefix!r} from {proc.args}: rc {proc.poll()}, stderr {proc.stderr.read()[-2000:]}")


def load_results(out: str) -> tuple[dict, dict]:
    """summary.json and timeseries.npz of a result folder (which must also hold plot.png)."""
    files = sorted(f for f in os.listdir(out) if not f.startswith(".") and os.path.isfile(os.path.join(out, f))
                   and f != "batch.json")  # (an experiment's folder is a batch: its manifest)
    assert files == ["plot.png", "summary.json", "timeseries.npz"]  # and no temporary file left
    with open(os.path.join(out, "summary.json")) as fh:
        summary = json.load(fh)
    with np.load(os.path.join(out, "timeseries.npz")) as z:
        series = {k: z[k] for k in z.files}
    for key in (*results.REQUIRED_KEYS, "status"):
        assert key in summary, key
    return summary, series


# ---------------------------------------------------------------- signals and errors


@pytest.mark.slow
def test_sigint_and_sigterm_mid_run_leave_complete_interrupted_results(tmp_path):
    """walk.py takes SIGTERM, stand.py SIGINT, both in their control loops; a second walk.py on
    the same --out is refused while the first one writes it."""
    walk_out, stand_out = str(tmp_path / "walk"), str(tmp_path / "stand")
    walk = script("walk", "--duration", "30", "--out", walk_out, cwd=str(tmp_path))
    stand = script("stand", "--duration", "30", "--out", stand_out, cwd=str(tmp_path))
    for proc, sig in ((walk, signal.SIGTERM), (stand, signal.SIGINT)):
        wait_for_line(proc, "running")
    same = script("walk", "--duration", "1", "--out", walk_out, cwd=str(tmp_path))
    _, err = same.communicate(timeout=300)
    assert same.returncode == 2 and "being written by another run" in err and len(err.strip().splitlines()) == 1, err
    time.sleep(1.0)  # a few hundred ticks
    for proc, sig in ((walk, signal.SIGTERM), (stand, signal.SIGINT)):
        proc.send_signal(sig)
    for proc, out, sig in ((walk, walk_out, "SIGTERM"), (stand, stand_out, "SIGINT")):
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 130, err
        assert "Traceback" not in err, err
        # one line for the stop ("SIGTERM: stopping at the end of this tick"; the run's own line is INFO)
        assert len([ln for ln in err.splitlines() if sig in ln]) == 1, err
        summary, series = load_results(out)
        assert summary["status"] == "interrupted" and summary["message"] == sig
        assert 0 < summary["ticks"] < 30000 and not summary["fell"]
        n = summary["ticks"]
        per_tick = [k for k, v in series.items() if not k.startswith("step_")]
        assert all(len(series[k]) == n for k in per_tick), {k: len(series[k]) for k in per_tick}  # whole ticks only
        assert summary["sim_time_s"] == pytest.approx(n * 0.001)


def test_signal_while_the_models_load_still_writes_the_folder(tmp_path):
    out = str(tmp_path / "early")
    proc = script("walk", "--duration", "30", "--out", out, cwd=str(tmp_path))
    deadline = time.monotonic() + 300
    while not os.path.isfile(os.path.join(out, ".lock")):  # the folder is taken: the setup has begun
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "Traceback" not in err, err
    summary, series = load_results(out)
    assert summary["status"] == "interrupted"  # before or after the first tick, the folder is complete
    assert summary["ticks"] == len(series.get("t", []))


#: run an example script after making ``module.cls.name`` raise on its call number ``calls + 1``
INJECT = """
import importlib, runpy, sys
module, cls, name, calls, path, *args = sys.argv[1:]
target = getattr(importlib.import_module(module), cls) if cls != "-" else importlib.import_module(module)
original = getattr(target, name)
count = [0]

def wrapper(*a, **k):
    count[0] += 1
    if count[0] > int(calls):
        raise RuntimeError(f"injected fault in {cls if cls != '-' else module}.{name}")
    return original(*a, **k)

setattr(target, name, wrapper)
sys.argv = [path, *args]
runpy.run_path(path, run_name="__main__")
"""


def run_with_fault(target: str, calls: int, name: str, *args: str) -> subprocess.CompletedProcess:
    """``examples/<name>.py args`` with ``target`` (``module:Class.method`` or ``module:function``)
    failing after ``calls`` calls."""
    module, _, attr = target.partition(":")
    cls, _, meth = attr.rpartition(".")
    cmd = [sys.executable, "-c", INJECT, module, cls or "-", meth, str(calls), script_path(name), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def test_exception_in_the_controller_leaves_error_results(tmp_path):
    out = str(tmp_path / "walk")
    proc = run_with_fault("walking.biped:WalkingController.update", 300, "walk", "--duration", "5", "--out", out)
    summary, series = load_results(out)
    assert proc.returncode == 1 == results.exit_status(summary), proc.stderr[-2000:]
    assert summary["status"] == "error"
    assert "injected fault in WalkingController.update" in summary["message"]
    assert summary["ticks"] == 300 and len(series["t"]) == 300 and len(series["predicted_state"]) == 300


def test_exception_in_the_engine_leaves_error_results(tmp_path):
    out = str(tmp_path / "stand")
    run_with_fault("backends.mujoco_backend:MujocoBackend.step", 200, "stand", "--duration", "5", "--out", out)
    summary, series = load_results(out)
    assert summary["status"] == "error" and "MujocoBackend.step" in summary["message"]
    assert summary["ticks"] == 200 == len(series["t"])  # the tick that failed is not recorded


def test_exception_while_loading_leaves_error_results(tmp_path):
    out = str(tmp_path / "stand")
    run_with_fault("robots:load", 0, "stand", "--duration", "1", "--out", out)
    summary, series = load_results(out)
    assert summary["status"] == "error" and "robots.load" in summary["message"]
    assert summary["ticks"] == 0 and series == {} and "plot_error" in summary


@pytest.mark.slow
def test_experiment_interrupted_keeps_finished_runs_and_writes_its_comparison(tmp_path):
    out = str(tmp_path / "e4")
    proc = script("experiment", "e4", "--controllers", "hlip", "adaptive-state", "--duration", "30", "--out", out,
                  cwd=str(tmp_path))
    wait_for_line(proc, "running hlip")  # the first walk's loop
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130 and "Traceback" not in err, err
    summary, _ = load_results(out)
    assert summary["status"] == "interrupted"
    assert [(r["label"], r["status"]) for r in summary["runs"]] == [("hlip", "interrupted"),
                                                                   ("adaptive-state", "not run")]
    first, _ = load_results(os.path.join(out, "hlip"))
    assert first["status"] == "interrupted" and first["ticks"] > 0
    assert not os.path.exists(os.path.join(out, "adaptive-state"))


# ---------------------------------------------------------------- run folders


def _take_default_folder(cwd: str, barrier, queue) -> None:
    os.chdir(cwd)
    barrier.wait(timeout=120)  # all processes take their folder at the same moment
    queue.put(results.run_dir(Namespace(out=None, example="walk", overwrite=False)))


def test_default_folders_are_distinct_for_runs_started_together(tmp_path):
    ctx = multiprocessing.get_context("fork")
    n = 8
    barrier, queue = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_take_default_folder, args=(str(tmp_path), barrier, queue)) for _ in range(n)]
    for p in procs:
        p.start()
    folders = [queue.get(timeout=120) for _ in range(n)]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    assert len(set(folders)) == n and all(f.startswith(os.path.join("runs", "walk-")) for f in folders)
    assert len({f.split("-")[2] for f in folders}) <= 2  # the same second (or two): only the suffix differs
    # the real script, three at once from one folder
    (tmp_path / "real").mkdir()
    procs = [script("walk", "--duration", "0.02", cwd=str(tmp_path / "real")) for _ in range(3)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    runs = sorted(os.listdir(tmp_path / "real" / "runs"))
    assert len(runs) == 3
    for r in runs:
        summary, _ = load_results(str(tmp_path / "real" / "runs" / r))
        assert summary["status"] == "completed" and summary["ticks"] == 20


def test_out_with_results_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    (out / ".lock").write_text("")  # (a run of ours wrote this folder: it takes its lock first)
    (out / "summary.json").write_text("{}")
    (out / "plot.png").write_text("old")
    args = Namespace(out=str(out), example="walk", overwrite=False)
    with pytest.raises(SystemExit) as exc:
        results.run_dir(args)
    assert exc.value.code == 2 and "already holds results" in capsys.readouterr().err
    args.overwrite = True
    assert results.run_dir(args) == str(out)
    assert not (out / "summary.json").exists() and not (out / "plot.png").exists()  # nothing of the old run mixes in
    results.release_folder(str(out))
    sweep_like = tmp_path / "sweep"  # a batch checks the folder itself (harness.batch.open_batch)
    (sweep_like / "runs").mkdir(parents=True)
    (sweep_like / "summary.json").write_text("{}")
    assert results.run_dir(Namespace(out=str(sweep_like), example="sweep", overwrite=False), batch=True) == str(sweep_like)
    results.release_folder(str(sweep_like))
    assert (sweep_like / "summary.json").exists()


def test_files_are_written_atomically(tmp_path):
    series = recorder.TimeSeries()
    series.add(t=0.0, x=[1.0, 2.0])
    results.finish(str(tmp_path), {k: 0 for k in results.REQUIRED_KEYS}, series, lambda s, path: open(path, "w").close())
    assert sorted(os.listdir(tmp_path)) == ["plot.png", "summary.json", "timeseries.npz"]  # no temporary left
    with open(tmp_path / "summary.json") as fh:
        assert json.load(fh)["status"] == "completed"
    results.write_json(str(tmp_path / "x.json"), {"a": float("nan"), "b": [np.inf, 1.0]})
    assert json.loads((tmp_path / "x.json").read_text()) == {"a": None, "b": [None, 1.0]}  # standard JSON


# ---------------------------------------------------------------- the model cache


def test_damaged_cache_entries_are_regenerated_with_one_line(tmp_path, monkeypatch, caplog):
    import robots

    monkeypatch.setenv("STEPWISE_CACHE", str(tmp_path / "cache"))
    good = robots.load("cassie")
    with open(good.mjcf_path) as fh:
        mjcf = fh.read()
    stand = os.path.join(good.cache_dir, "stand.json")
    with open(stand) as fh:
        pose = fh.read()
    damages = {
        "truncated MJCF": lambda: open(good.mjcf_path, "r+").truncate(len(mjcf) // 3),
        "empty stand.json": lambda: open(stand, "w").close(),
        "stand.json of other joints": lambda: open(stand, "w").write('{"keyframe": {"x": 0}, "base_pose": [0,0,0,0,0,0,1]}'),
        "missing URDF": lambda: os.remove(good.urdf_path),
    }
    for what, damage in damages.items():
        damage()
        caplog.clear()
        with caplog.at_level(logging.INFO, logger="robots"):
            again = robots.load("cassie")
        lines = [r for r in caplog.records if r.name.startswith("robots")]
        assert len(lines) == 1 and "regenerating" in lines[0].getMessage(), (what, [r.getMessage() for r in lines])
        assert again.cache_dir == good.cache_dir
        with open(again.mjcf_path) as fh:
            assert fh.read() == mjcf, what
        with open(stand) as fh:
            assert fh.read() == pose, what
        np.testing.assert_allclose(again.q_stand, good.q_stand)
    # PyBullet's rotor URDF (a cache file of the backend) is rewritten when damaged too
    import glob

    import backends

    backends.make("pybullet", good).close()
    (rotors,) = glob.glob(os.path.join(str(tmp_path / "cache"), "backends", "*-rotors-*.urdf"))
    size = os.path.getsize(rotors)
    open(rotors, "r+").truncate(size // 2)
    sim = backends.make("pybullet", good)
    sim.step(np.zeros(sim.nu))
    sim.close()
    assert os.path.getsize(rotors) == size


def test_cache_key_includes_where_the_meshes_are():
    from robots.cache import entry_key

    src = os.path.join(REPO, "pyproject.toml")
    a = entry_key([src], ["/venv-a/meshes/pelvis.stl"], "Variant()", "3.4")
    assert a == entry_key([src], ["/venv-a/meshes/pelvis.stl"], "Variant()", "3.4")
    assert a != entry_key([src], ["/venv-b/meshes/pelvis.stl"], "Variant()", "3.4")
    assert a != entry_key([src], ["/venv-a/meshes/pelvis.stl"], "Variant()", "3.5")


LOAD = """
import logging, sys
logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
import robots
robots.load("cassie", payload_mass=3.0)
"""


def test_concurrent_first_loads_generate_the_entry_once(tmp_path):
    env = {**os.environ, "STEPWISE_CACHE": str(tmp_path / "cache")}
    procs = [subprocess.Popen([sys.executable, "-c", LOAD], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for _ in range(3)]
    logs = []
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
        logs.append(err)
    assert sum(e.count("generating") for e in logs) == 1, logs
    assert not any("regenerating" in e for e in logs), logs
    entries = [d for d in os.listdir(tmp_path / "cache") if not d.endswith(".lock")]
    assert len(entries) == 1 and sorted(os.listdir(tmp_path / "cache" / entries[0])) == \
        ["cassie+payload3.urdf", "cassie+payload3.xml", "stand.json"]


# ---------------------------------------------------------------- bad input

BAD = [  # (script, arguments, what the one line must say)
    ("walk", ["--duration", "inf"], "--duration"),
    ("walk", ["--duration", "-1"], "--duration"),
    ("walk", ["--gamma", "-1"], "--gamma"),
    ("walk", ["--slope", "2"], "--slope"),
    ("walk", ["--drag", "a:b"], "--drag"),
    ("walk", ["--payload", "-1"], "--payload"),
    ("walk", ["--payload", "nan"], "--payload"),
    ("walk", ["--leg-scale", "0"], "--leg-scale"),
    ("walk", ["--accel", "nan"], "--accel"),
    ("walk", ["--velocity-bias", "nan"], "--velocity-bias"),
    ("walk", ["--profile", "nan:0:5"], "--profile"),
    ("walk", ["--profile", "1:0:nan"], "--profile"),
    ("walk", ["--profile", ""], "--profile"),
    ("walk", ["--push", "40:0:x:1"], "--push"),
    ("walk", ["--T", "0"], "--T"),
    ("walk", ["--z0", "nan"], "--z0"),
    ("walk", ["--seed", "-3"], "--seed"),
    ("walk", ["--controller", "mpc"], "--controller"),
    ("walk", ["--plant-seed", "1", "--plant-factors", "wind"], "wind"),
    ("walk", ["--out", "A_FILE"], "--out"),
    ("walk", ["--out", "/proc/stepwise-x"], "--out"),
    ("stand", ["--push", "nan"], "--push"),
    ("stand", ["--push-for", "0"], "--push-for"),
    ("stand", ["--dip", "0.5"], "--dip"),
    ("stand", ["--robot", "atlas"], "--robot"),
    ("stand", ["--backend", "bullet"], "--backend"),
    ("experiment", ["e5", "--forces", "nan"], "--forces"),
    ("experiment", ["e7", "--gammas", "0"], "--gammas"),
    ("experiment", ["e2", "--jobs", "0"], "--jobs"),
    ("sweep", ["--plants", "-1"], "--plants"),
    ("sweep", ["--plateau", "inf"], "--plateau"),
    ("sweep", ["--factors", "mass,wind"], "wind"),
    ("replay", ["MISSING_DIR"], "RUN_DIR"),
    ("replay", ["A_FILE"], "RUN_DIR"),
    ("replay", ["TRUNCATED_NPZ"], "RUN_DIR"),
    ("replay", ["EMPTY_RUN", "--hold", "inf"], "--hold"),
    # issue #27: values that load a model and then overflow, flood or are ignored
    ("walk", ["--duration", "1e300"], "--duration"),
    ("walk", ["--duration", "100001"], "--duration"),
    ("walk", ["--profile", "0:0:1e300"], "--profile"),
    ("walk", ["--push", "40:0:1e300:0.2"], "--push"),
    ("walk", ["--T", "1e-9"], "--T"),
    ("walk", ["--T", "5"], "--T"),
    ("walk", ["--z0", "5"], "--z0"),
    ("walk", ["--z0", "0.1"], "--z0"),
    ("walk", ["--seed", "4294967296"], "--seed"),
    ("walk", ["--plant-seed", "4294967296"], "--plant-seed"),
    ("walk", ["--plant-factors", "foo"], "--plant-seed"),
    ("walk", ["--plant-scale", "2"], "--plant-seed"),
    ("walk", ["--plant-seed", "1", "--plant-scale", "1000"], "--plant-scale"),
    ("walk", ["--viz", "garbage"], "--viz"),
    ("walk", ["--viz", "tcp://127.0.0.1:99999"], "--viz"),
    ("path", ["--path", "FAR_CSV"], "--path"),
    ("path", ["--duration", "1e300"], "--duration"),
    ("stand", ["--seed", "99999999999"], "--seed"),
    ("stand", ["--robot", "NOT_XML.toml"], "not XML"),
    ("stand", ["--viz", "garbage"], "--viz"),
    ("experiment", ["e4", "--jobs", "100000", "--duration", "1"], "--jobs"),
    ("experiment", ["e4", "--plant-factors", "mass"], "--plant-seed"),
    ("sweep", ["--jobs", "100000"], "--jobs"),
    ("sweep", ["--plant-scale", "1000"], "--plant-scale"),
    ("sweep", ["--first-plant", "4294967295", "--plants", "2"], "2^32"),
    ("sweep", ["--ray", "127.0.0.1:1"], "no Ray cluster answers"),
    ("replay", ["EMPTY_RUN", "--hold", "1e300"], "--hold"),
    ("replay", ["EMPTY_RUN", "--viz", "garbage"], "--viz"),
    # issue #36: inputs checked late, or a traceback where one line is promised
    ("sweep", ["--plants", "4000000000"], "--plants"),
    ("sweep", ["--plant-seeds", "3", "5", "3"], "--plant-seeds"),
    ("sweep", ["--factors", ""], "--factors"),
    ("experiment", ["all", "--seeds", "1000000000"], "--seeds"),
    ("experiment", ["all", "--seed", "4294967295", "--seeds", "2"], "2^32"),
    ("experiment", ["all", "--ray", "127.0.0.1:1"], "no Ray cluster answers"),
    ("walk", ["--robot", "NOT_XML.toml"], "not XML"),
    ("walk", ["--out", ""], "--out"),
    ("walk", ["--plant-seed", "1", "--plant-factors", ""], "--plant-factors"),
    ("path", ["--path", "/proc/self/mem"], "--path"),
    ("path", ["--path", "TWICE_CSV"], "TWICE_CSV"),
    ("plant", ["check", "A_FILE", "A_FILE", "--robot", "atlas"], "--robot"),
    ("plant", ["calibrate", "A_FILE", "A_FILE", "--out", "NO_SUCH_DIR/new.toml"], "--out"),
    ("walk", ["--gamma", "1e300"], "--gamma"),
    ("path", ["--speed", "1e-300"], "--speed"),
    ("stand", ["--push-at", "1e300"], "--push-at"),
]


def not_xml_spec(folder) -> str:
    """A robot spec TOML (the Go2's) whose URDF is not XML."""
    from robots import go2

    (folder / "not-xml.urdf").write_text("this is not XML\n")
    lines = ['name = "notxml"', 'urdf = "not-xml.urdf"', 'base = "base"', 'visuals = "collision"',
             'leg_links = ["*_hip", "*_thigh", "*_calf", "*_foot"]']
    for leg in go2.LEGS:
        lines += ["[[feet]]", f'name = "{leg}"', f'body = "{leg}_foot"', f"points = [[0.0, 0.0, {-go2.FOOT_BOTTOM}]]",
                  f"radius = {go2.FOOT_RADIUS}"]
    lines += ["[stand]", f"height = {go2.STAND_HEIGHT}", "[stand.angles]"]
    lines += [f"{j} = {a}" for j, a in go2.STAND_ANGLES.items()]
    (folder / "NOT_XML.toml").write_text("\n".join(lines) + "\n")
    return str(folder / "NOT_XML.toml")


#: the cases run as child processes: one per script (the whole contract: one line on the real
#: stderr, exit status 2, no traceback, no folder), and those that would reach for a Ray cluster
#: or read /proc/self/mem from the test process; the others are refused in this process
#: (example_runs.refusal: the script's main on the arguments), with the same checks
IN_CHILD = {("walk", ("--duration", "inf")), ("walk", ("--robot", "NOT_XML.toml")), ("stand", ("--backend", "bullet")),
            ("experiment", ("e7", "--gammas", "0")), ("sweep", ("--factors", "mass,wind")),
            ("replay", ("TRUNCATED_NPZ",)), ("path", ("--path", "FAR_CSV")),
            ("plant", ("check", "A_FILE", "A_FILE", "--robot", "atlas")),
            ("sweep", ("--ray", "127.0.0.1:1")), ("experiment", ("all", "--ray", "127.0.0.1:1")),
            ("path", ("--path", "/proc/self/mem"))}


def bad_input_folder(tmp_path) -> None:
    """The files the BAD cases name (relative to ``tmp_path``, their working folder)."""
    (tmp_path / "A_FILE").write_text("not a folder")
    np.savez(tmp_path / "full.npz", t=np.arange(100.0), q=np.zeros((100, 31)))
    (tmp_path / "TRUNCATED_NPZ").write_bytes((tmp_path / "full.npz").read_bytes()[:300])
    (tmp_path / "EMPTY_RUN").mkdir()
    (tmp_path / "FAR_CSV").write_text("0,0\n1e300,0\n")
    (tmp_path / "TWICE_CSV").write_text("0,0\n0,0\n1,1\n")
    not_xml_spec(tmp_path)


def test_bad_options_are_one_line_and_exit_status_2(tmp_path, monkeypatch):
    bad_input_folder(tmp_path)
    assert IN_CHILD <= {(name, tuple(args)) for name, args, _ in BAD}
    failures = []
    monkeypatch.chdir(tmp_path)
    for name, args, needle in BAD:
        if (name, tuple(args)) in IN_CHILD:
            continue
        code, err = example_runs.refusal(name, *args)
        lines = err.strip().splitlines()
        if code != 2 or len(lines) != 1 or needle not in lines[0] or "Traceback" in err:
            failures.append((name, args, code, err[-500:]))
    pending = [case for case in BAD if (case[0], tuple(case[1])) in IN_CHILD]
    while pending:  # two at a time (the machine has two cores)
        batch, pending = pending[:2], pending[2:]
        procs = [(case, script(case[0], *case[1], cwd=str(tmp_path))) for case in batch]
        for (name, args, needle), proc in procs:
            _, err = proc.communicate(timeout=300)
            lines = err.strip().splitlines()
            if proc.returncode != 2 or len(lines) != 1 or needle not in lines[0] or "Traceback" in err:
                failures.append((name, args, proc.returncode, err[-500:]))
    assert not failures, failures
    assert not os.path.exists(tmp_path / "runs")  # no run folder was made for any of them


HELP = """
import runpy, sys
path = sys.argv[1]
sys.argv = [path, "--help"]
try:
    runpy.run_path(path, run_name="__main__")
except SystemExit as exc:
    assert exc.code in (0, None), exc.code
print("LOADED", [m for m in ("pinocchio", "scipy", "mujoco", "pybullet", "matplotlib", "proxsuite") if m in sys.modules])
"""


def test_help_imports_no_heavy_module():
    """--help answers before the heavy modules load (importing them made it take 3-8 s)."""
    for name in ("walk", "stand", "experiment", "sweep", "replay"):
        res = subprocess.run([sys.executable, "-c", HELP, script_path(name)], capture_output=True,
                             text=True, timeout=120, cwd=EXAMPLES)
        assert res.returncode == 0, res.stderr
        assert "usage:" in res.stdout and "LOADED []" in res.stdout, (name, res.stdout[-300:])


def test_public_configs_refuse_bad_values():
    import backends
    import planners
    import robots
    from wbc.controller import Gains, WbcConfig
    from walking import WalkingConfig

    assert cli.CONTROLLERS == planners.CONTROLLER_NAMES
    for kwargs in ({"gamma": -1.0}, {"gamma": float("nan")}, {"z0": float("inf")}, {"dead_zone": (0.0, -0.1)},
                   {"step_width": float("nan")}, {"gain": "pid"}, {"first_stance": "middle"}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            WalkingConfig(**kwargs)
    for kwargs in ({"mu": 0.0}, {"com": Gains(float("nan"), 1.0)}, {"loop_kp": -1.0}, {"spring_kd": float("inf")}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            WbcConfig(**kwargs)
    for kwargs in ({"payload_mass": float("nan")}, {"payload_mass": -1.0}, {"leg_mass_scale": 0.0},
                   {"payload_offset": (0.0, float("inf"), 0.0)}, {"plant": "plant7"}):
        with pytest.raises(ValueError, match="bad variant of 'cassie'"):
            robots.load("cassie", **kwargs)
    with pytest.raises(ValueError, match="unknown robot"):
        robots.load("atlas")
    cassie = robots.load("cassie")
    for kwargs in ({"slope": float("nan")}, {"friction": -1.0}, {"control_dt": 0.0}, {"slope_axis": "q"}):
        with pytest.raises(ValueError, match=next(iter(kwargs))):
            backends.make("mujoco", cassie, **kwargs)
    for bad in ([1.0, float("nan"), 0.0],):
        with pytest.raises(ValueError):
            backends.pulse(bad, 0.0, 1.0)


# ---------------------------------------------------------------- G1 in PyBullet


def test_g1_stands_in_pybullet(tmp_path):
    from example_runs import run_example

    summary = run_example("stand", tmp_path / "g1", "--robot", "g1", "--backend", "pybullet", "--duration", "0.3",
                          "--no-plot")
    assert summary["status"] == "completed" and summary["ticks"] == 300 and summary["qp_failures"] == 0
    assert summary["max_tilt_deg"] < 1.0
