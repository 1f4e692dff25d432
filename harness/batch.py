"""Many runs of the example scripts: a run list, resumable result folders, a local pool of
processes or a Ray cluster behind the same interface.

A :class:`RunSpec` names an example script, its arguments and its output folder;
:func:`execute` runs it as a child process (``python examples/<example>.py <argv> --out
<out>``), its printout in ``<out>/log.txt`` (or on this process's own output) and returns its
``summary.json`` with the spec's labels; a pool (:class:`LocalPool`, :class:`RayPool`) runs
many and yields their records as they finish. :func:`run_all` skips the runs whose folder
already holds a finished summary (:func:`harness.results.finished_summary`), so an
interrupted batch resumes.

Stopping: a KeyboardInterrupt in the waiting process (SIGINT, or SIGTERM through a
:class:`harness.results.RunGuard`) drops the runs not started and passes the signal on to the
running ones, which stop at their next tick and write their folders (status
``interrupted``); the pool returns once they have.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field

from .results import FINAL_STATUSES, finished_summary, read_summary, stop_requested

log = logging.getLogger(__name__)

__all__ = ["RunSpec", "execute", "finished_summary", "LocalPool", "RayPool", "run_all", "FINAL_STATUSES"]

#: environment of pool children running side by side: one BLAS thread each (the runs are the parallelism)
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@dataclass(frozen=True)
class RunSpec:
    """One run: ``python <script> <argv> --out <out> [--overwrite]``, with labels for the report.

    Attributes:
        example: the example's name (``walk``: ``examples/walk.py``), for the replay command.
        argv: arguments, without ``--out``.
        out: result folder of the run.
        labels: what the report groups by (e.g. controller, scenario, plant), JSON-ready.
        script: path of the script (default ``examples/<example>.py`` from the working folder).
        overwrite: add ``--overwrite`` (a run not finished before is run again into its folder).
    """

    example: str
    argv: tuple[str, ...]
    out: str
    labels: dict = field(default_factory=dict, hash=False, compare=False)
    script: str | None = field(default=None, compare=False)
    overwrite: bool = field(default=True, compare=False)

    def command(self) -> str:
        """The shell command that replays this run (into a new default folder)."""
        return " ".join(["python", f"examples/{self.example}.py", *self.argv])

    def process_args(self) -> list[str]:
        script = self.script or os.path.join("examples", f"{self.example}.py")
        return [sys.executable, script, *self.argv, "--out", self.out, *(["--overwrite"] if self.overwrite else [])]


def _record(spec: RunSpec, returncode: int) -> dict:
    """The record of a finished child: its summary.json (or an error record) with the spec's labels."""
    summary = read_summary(spec.out) if returncode != 2 else None
    if summary is None:
        message = "refused: exit 2" if returncode == 2 else f"exit {returncode} without a summary.json (see its log)"
        summary = {"status": "error", "message": message, "fell": False}
    return {**summary, "labels": dict(spec.labels), "out": spec.out, "command": spec.command()}


class _Children:
    """The child processes running now, to pass a stop signal on to them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopping = False

    def start(self, args: list[str], **popen) -> subprocess.Popen | None:
        with self._lock:
            if self.stopping:
                return None
            proc = subprocess.Popen(args, **popen)
            self._procs.add(proc)
            return proc

    def done(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(proc)

    def stop(self, signum: int) -> None:
        """No new child from now on; ``signum`` to each running one."""
        with self._lock:
            self.stopping = True
            for proc in self._procs:
                if proc.poll() is None:
                    try:
                        proc.send_signal(signum)
                    except OSError:
                        pass


def _stop_signal() -> int:
    """The signal to pass on to the children: the one this process got (SIGTERM if none is known)."""
    return stop_requested() or signal.SIGTERM


def execute(spec: RunSpec, capture: bool = True, env: dict | None = None, children: _Children | None = None) -> dict:
    """Run ``spec`` as a child process; return its summary with the spec's labels (``labels``,
    ``out``, ``command``).

    ``capture``: the child's printout goes to ``<out>/log.txt`` (else to this process's
    stdout and stderr). A child that exits without a summary (refused: exit status 2, or a
    crash) gives an ``error`` record. A KeyboardInterrupt while waiting passes the signal on
    to the child, waits for it to write its folder and is raised again.
    """
    os.makedirs(spec.out, exist_ok=True)
    children = children or _Children()
    fh = open(os.path.join(spec.out, "log.txt"), "w") if capture else None
    try:
        popen = dict(stdout=fh, stderr=subprocess.STDOUT) if capture else {}
        proc = children.start(spec.process_args(), env=env, **popen)
        if proc is None:  # the batch is stopping
            raise KeyboardInterrupt("stopped before this run started")
        try:
            try:
                returncode = proc.wait()
            except KeyboardInterrupt:
                children.stop(_stop_signal())
                proc.wait()
                raise
        finally:
            children.done(proc)
    finally:
        if fh is not None:
            fh.close()
    return _record(spec, returncode)


class LocalPool:
    """Runs specs as ``jobs`` child processes at a time on this machine.

    ``capture``: each run's printout to its ``log.txt`` (else on this process's output).
    With ``jobs > 1`` the children run one BLAS thread each.
    """

    def __init__(self, jobs: int = 1, capture: bool = True) -> None:
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        self.jobs, self.capture = jobs, capture

    def run(self, specs: list[RunSpec]) -> Iterator[dict]:
        """Yield each spec's record as it finishes (any order with ``jobs > 1``)."""
        children = _Children()
        if self.jobs == 1:
            for s in specs:
                yield execute(s, self.capture, children=children)
                if stop_requested() is not None:  # a signal between two runs: the batch stops too
                    raise KeyboardInterrupt(f"signal {stop_requested()}")
            return
        env = {**os.environ, **ONE_THREAD}
        pool = ThreadPoolExecutor(self.jobs)
        futures = [pool.submit(execute, s, self.capture, env, children) for s in specs]
        try:
            for f in as_completed(futures):
                try:
                    yield f.result()
                except KeyboardInterrupt:  # (a run not started because the batch stops)
                    continue
        except BaseException:
            children.stop(_stop_signal())  # each running child writes its folder, then the pool closes
            for f in futures:
                f.cancel()
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


class RayPool:
    """Runs specs as Ray tasks, one CPU each (each task runs the script as a child process).

    Args:
        address: None for Ray's local mode: a Ray instance started on this machine with
            ``jobs`` CPUs (Ray 2.x dropped the old serial ``local_mode``; this is what
            ``ray.init()`` without an address does), or the address of a running cluster
            (``"auto"``, ``"ray://host:10001"``, ``"host:6379"``).
        jobs: CPUs of the local instance (None: all).
    """

    def __init__(self, address: str | None = None, jobs: int | None = None) -> None:
        try:
            import ray
        except ImportError:
            raise RuntimeError("--ray needs Ray: pip install 'stepwise[ray]' (or pip install ray)") from None
        self.ray = ray
        kwargs = dict(ignore_reinit_error=True, include_dashboard=False, log_to_driver=False,
                      logging_level=logging.ERROR, runtime_env={"env_vars": dict(ONE_THREAD)})
        if address is None:
            ray.init(num_cpus=jobs, **kwargs)
        else:
            ray.init(address=address, **kwargs)
        self._task = ray.remote(num_cpus=1)(_ray_execute)

    def run(self, specs: list[RunSpec]) -> Iterator[dict]:
        ray = self.ray
        cwd = os.getcwd()
        pending = [self._task.remote(s, cwd) for s in specs]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                yield ray.get(done[0])
        except BaseException:
            for ref in pending:
                ray.cancel(ref)  # a KeyboardInterrupt in the task: it stops its child, which writes its folder
            if pending:
                ray.wait(pending, num_returns=len(pending), timeout=120)
            raise

    def close(self) -> None:
        self.ray.shutdown()


def _ray_execute(spec: RunSpec, cwd: str) -> dict:
    """A Ray task: :func:`execute` from the driver's working folder (relative paths hold)."""
    os.chdir(cwd)
    return execute(spec, True, {**os.environ, **ONE_THREAD})


def run_all(specs: Iterable[RunSpec], pool, progress: bool = True) -> list[dict]:
    """Run every spec not finished yet (resuming), through ``pool``; return all records.

    Records of finished runs are read back from their folders. ``progress`` shows a tqdm
    bar over runs. A KeyboardInterrupt stops the pool and is re-raised after the records
    gathered so far are returned through the exception's ``records`` attribute.
    """
    specs = list(specs)
    records: list[dict] = []
    todo = []
    for s in specs:
        done = finished_summary(s.out)
        if done is None:
            todo.append(s)
        else:
            records.append({**done, "labels": dict(s.labels), "out": s.out, "command": s.command()})
    if records:
        log.warning("resuming: %d of %d runs already finished, %d to run", len(records), len(specs), len(todo))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(specs), initial=len(records), desc="runs", unit="run")
    try:
        for rec in pool.run(todo):
            records.append(rec)
            if bar is not None:
                bar.set_postfix_str(f"{rec.get('status')}: {os.path.basename(rec['out'])}", refresh=False)
                bar.update(1)
    except KeyboardInterrupt as exc:
        exc.records = records  # type: ignore[attr-defined]
        raise
    finally:
        if bar is not None:
            bar.close()
    return records
