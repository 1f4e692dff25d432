"""One way to run many example runs: a run list, resumable result folders, a local process
pool or a Ray cluster behind the same interface.

Used by ``examples/sweep.py`` (and usable by any batch of runs): a :class:`RunSpec` names an
example script (its ``main(argv)``), its arguments and its output folder; :func:`execute`
runs one in the calling process with its printout sent to ``<out>/log.txt``; a pool
(:class:`LocalPool`, :class:`RayPool`) runs many and yields their summaries as they finish.
A run whose folder already holds a ``summary.json`` with a final status (``completed`` or
``fell``) is not run again (:func:`finished_summary`), so an interrupted batch resumes.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import logging
import os
import signal
import sys
from collections.abc import Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

log = logging.getLogger("examples.runner")

EXAMPLES_DIR = os.path.dirname(os.path.abspath(__file__))
#: statuses after which a run is not repeated on resume
FINAL_STATUSES = ("completed", "fell")


@dataclass(frozen=True)
class RunSpec:
    """One run: ``examples/<example>.py <argv> --out <out>``, with labels for the report.

    Attributes:
        example: script name in ``examples/`` (its module must have ``main(argv) -> dict``).
        argv: arguments, without ``--out``.
        out: result folder of the run.
        labels: what the report groups by (e.g. controller, scenario, plant), JSON-ready.
    """

    example: str
    argv: tuple[str, ...]
    out: str
    labels: dict = field(default_factory=dict, hash=False, compare=False)

    def command(self) -> str:
        """The shell command that replays this run (into a new default folder)."""
        return " ".join(["python", f"examples/{self.example}.py", *self.argv])


def finished_summary(out: str) -> dict | None:
    """The summary of a finished run in ``out`` (status completed or fell), else None."""
    path = os.path.join(out, "summary.json")
    try:
        with open(path) as fh:
            summary = json.load(fh)
    except (OSError, ValueError):
        return None
    return summary if summary.get("status", "completed" if "fell" in summary else None) in FINAL_STATUSES else None


def execute(spec: RunSpec) -> dict:
    """Run ``spec`` here; return its summary with the spec's labels added (``labels``, ``out``).

    The script's printout goes to ``<out>/log.txt``. An exception that escapes the script
    (it should not: examples record errors in their summary) becomes an ``error`` record.
    A run not finished before (interrupted, error) is run again into its folder (``--overwrite``).
    """
    if EXAMPLES_DIR not in sys.path:
        sys.path.insert(0, EXAMPLES_DIR)
    os.makedirs(spec.out, exist_ok=True)
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    with open(os.path.join(spec.out, "log.txt"), "w") as fh, contextlib.redirect_stdout(fh), \
            contextlib.redirect_stderr(fh):
        handler = logging.StreamHandler(fh)
        handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
        root.handlers, root.level = [handler], logging.WARNING
        try:
            module = importlib.import_module(spec.example)
            summary = module.main([*spec.argv, "--out", spec.out, "--overwrite"])
        except SystemExit as exc:  # argparse refusals
            summary = {"status": "error", "message": f"refused: exit {exc.code}", "fell": False}
        except Exception as exc:  # noqa: BLE001 - reported in the record
            summary = {"status": "error", "message": f"{type(exc).__name__}: {exc}", "fell": False}
        finally:
            root.handlers, root.level = saved
    return {**summary, "labels": dict(spec.labels), "out": spec.out, "command": spec.command()}


class LocalPool:
    """Runs specs in ``jobs`` local processes (``jobs == 1``: in this process)."""

    def __init__(self, jobs: int = 1) -> None:
        if jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {jobs}")
        self.jobs = jobs

    def run(self, specs: list[RunSpec]) -> Iterator[dict]:
        """Yield each spec's record as it finishes (any order).

        On a KeyboardInterrupt (SIGINT, or SIGTERM through :class:`common.RunGuard`) the runs
        not started are dropped and the running ones get SIGTERM, so each writes its results
        (status ``interrupted``) before the pool closes.
        """
        if self.jobs == 1:
            from harness.results import stop_requested

            for s in specs:
                rec = execute(s)
                yield rec
                if stop_requested() is not None:  # the run took the signal; the batch stops too
                    raise KeyboardInterrupt(f"signal {stop_requested()}")
            return
        with ProcessPoolExecutor(self.jobs, initializer=_worker_init) as pool:
            futures = [pool.submit(execute, s) for s in specs]
            try:
                for f in as_completed(futures):
                    yield f.result()
            except BaseException:
                stop_workers(pool, futures)
                raise

    def close(self) -> None:
        pass


class RayPool:
    """Runs specs as Ray tasks, one CPU each.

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
        repo = os.path.dirname(EXAMPLES_DIR)
        env = {"env_vars": {"PYTHONPATH": os.pathsep.join([EXAMPLES_DIR, repo]),
                            "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}}
        kwargs = dict(ignore_reinit_error=True, include_dashboard=False, log_to_driver=False,
                      logging_level=logging.ERROR, runtime_env=env)
        if address is None:
            ray.init(num_cpus=jobs, **kwargs)
        else:
            ray.init(address=address, **kwargs)
        self._task = ray.remote(num_cpus=1)(execute)

    def run(self, specs: list[RunSpec]) -> Iterator[dict]:
        ray = self.ray
        pending = [self._task.remote(s) for s in specs]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                yield ray.get(done[0])
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise

    def close(self) -> None:
        self.ray.shutdown()


def stop_workers(pool: ProcessPoolExecutor, futures) -> None:
    """Cancel the futures not started and send SIGTERM to the pool's live workers: a run in a
    worker then ends at its next tick and writes its results (status ``interrupted``)."""
    for f in futures:
        f.cancel()
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            with contextlib.suppress(OSError):
                os.kill(proc.pid, signal.SIGTERM)


def _worker_init() -> None:
    """Pool workers: one BLAS thread each (the runs are the parallelism), errors only; SIGINT
    and SIGTERM are left to the runs (:class:`common.RunGuard`) and ignored between them."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass
    logging.getLogger().setLevel(logging.ERROR)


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


__all__ = ["RunSpec", "execute", "finished_summary", "LocalPool", "RayPool", "run_all", "stop_workers", "FINAL_STATUSES"]
