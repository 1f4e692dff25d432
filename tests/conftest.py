import copy

import pytest

import robots
from example_runs import load_series, run_example


@pytest.fixture(scope="session")
def cassie():
    """The nominal Cassie model (generated once per session, cached on disk)."""
    return robots.load("cassie")


@pytest.fixture(scope="session")
def shared_run(tmp_path_factory):
    """``shared_run(name, *args)``: ``examples/<name>.py args`` run once per test session (a child
    process, :func:`example_runs.run_example`, into a folder of ``tmp_path_factory``), whichever
    tests ask for the same command line; returns ``(folder, summary, series)``, the summary and
    the series copies (a test cannot change what the next one reads; the folder is read-only by
    convention). A run that failed fails every test that asks for it, without running again.

    This is how several tests share one Cassie stand or one G1 stand: each keeps its own
    assertions, on the same run."""
    done: dict[tuple, tuple] = {}

    def run(name: str, *args: str):
        key = (name, args)
        if key not in done:
            out = tmp_path_factory.mktemp(f"shared-{name}") / "run"
            try:
                summary = run_example(name, out, *args)
                done[key] = (out, summary, load_series(out), None)
            except Exception as err:  # (an assertion of run_example, a timeout: the run itself failed)
                done[key] = (out, None, None, err)
        out, summary, series, err = done[key]
        if err is not None:
            raise AssertionError(f"the shared run {name} {' '.join(args)} failed: {err}")
        return out, copy.deepcopy(summary), {k: v.copy() for k, v in series.items()}

    return run
