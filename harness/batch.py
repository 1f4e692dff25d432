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
``interrupted``); the pool returns once they have, whatever further signals come
meanwhile (:func:`harness.signals.held`). A Ray batch does the same through a stop
flag its tasks poll (no task is cancelled: a cancelled task loses its run's folder). On Linux
each child also gets SIGTERM when the process that started it dies (even by SIGKILL), so it
writes its folder rather than running on alone.

A batch folder (:func:`open_batch`) holds a manifest, ``batch.json``: the run-shaping options
of the command that made it (with content hashes of the files it reads and the code version).
It also lists what the batch wrote (its run folders, as the pools start them, and its own
files): ``--overwrite`` removes those and nothing else (:func:`remove_batch`). Resuming it
with other run-shaping options is refused, naming the differences; a folder without a
manifest is never resumed, nor emptied, as a batch. A resume keeps a run only when its
folder is whole, finished and started with the run's arguments (:func:`check_run`); the
others run again, named in one line.

Ray on this machine (:class:`RayPool` without an address) listens on the loopback interface
only, with no dashboard; the pool checks the sockets of its processes and refuses to run on an
instance that listens elsewhere (Ray has no authentication: whoever reaches its ports runs
code as this user).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import ipaddress
import json
import logging
import os
import shlex
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field

from . import signals
from .cli import refuse
from .results import (BATCH_MANIFEST, FINAL_STATUSES, RESULT_FILES, RUN_OWN_FILES, check_finished, discard,
                      finished_summary, folder_in_use, read_summary, release_folder, run_dir, stop_requested,
                      write_json)

log = logging.getLogger(__name__)

__all__ = ["RunSpec", "execute", "finished_summary", "check_run", "finished_runs", "resume_line", "register_runs",
           "remove_batch", "LocalPool", "RayPool", "run_all", "FINAL_STATUSES",
           "NOT_RUN", "not_run_record", "open_batch", "read_manifest", "manifest_differences", "code_version",
           "file_digest", "check_ray_address", "open_ray_pool", "listening_sockets"]

#: environment of pool children running side by side: one BLAS thread each (the runs are the parallelism)
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: status of a run the batch never started (it stopped first)
NOT_RUN = "not run"
#: the manifest of a batch folder
MANIFEST = BATCH_MANIFEST
#: how often a running Ray task looks at the stop flag, s
STOP_POLL_S = 0.5
#: how long a stopping batch waits for its running runs to write their folders, s
STOP_WAIT_S = 300.0
#: how long a Ray address may take to answer a TCP connection, s
CONNECT_TIMEOUT_S = 5.0
_PR_SET_PDEATHSIG = 1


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
        """The shell command that replays this run (into a new default folder), each word
        quoted for a POSIX shell (``shlex.join``: a file name holding ``$(...)`` stays a name)."""
        return shlex.join(["python", f"examples/{self.example}.py", *self.argv])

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


def not_run_record(spec: RunSpec, message: str = "the batch stopped before this run started") -> dict:
    """The record of a run the batch never started (status ``not run``)."""
    return {"status": NOT_RUN, "message": message, "fell": False, "sim_time_s": 0.0, "ticks": 0, "qp_failures": 0,
            "labels": dict(spec.labels), "out": spec.out, "command": spec.command()}


def _libc_prctl():
    """libc's ``prctl`` (Linux), looked up once before any fork; None elsewhere."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _libc_prctl()


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """``preexec_fn`` of a batch child: SIGTERM when the thread that started it dies."""
    _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


class _Children:
    """The child processes running now, to pass a stop signal on to them."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._procs: set[subprocess.Popen] = set()
        self.stopping = False
        #: records of the runs that were running when the batch stopped (written once they end)
        self.stopped: list[dict] = []

    def start(self, args: list[str], **popen) -> subprocess.Popen | None:
        with self._lock:
            if self.stopping:
                return None
            if _PRCTL is not None:  # a child outlives no batch (its folder gets written, SIGTERM)
                popen.setdefault("preexec_fn", _die_with_parent)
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


def _wait(proc: subprocess.Popen, should_stop: Callable[[], bool] | None) -> int:
    """Wait for ``proc``; once ``should_stop()`` is true, SIGTERM it and wait for it to write its folder."""
    if should_stop is None:
        return proc.wait()
    while True:
        try:
            return proc.wait(timeout=STOP_POLL_S)
        except subprocess.TimeoutExpired:
            if should_stop():
                with contextlib.suppress(OSError):
                    proc.send_signal(signal.SIGTERM)
                return proc.wait()


def execute(spec: RunSpec, capture: bool = True, env: dict | None = None, children: _Children | None = None,
            should_stop: Callable[[], bool] | None = None) -> dict:
    """Run ``spec`` as a child process; return its summary with the spec's labels (``labels``,
    ``out``, ``command``).

    ``capture``: the child's printout goes to ``<out>/log.txt`` (else to this process's
    stdout and stderr). A child that exits without a summary (refused: exit status 2, or a
    crash) gives an ``error`` record. A KeyboardInterrupt while waiting passes the signal on
    to the child, waits for it to write its folder and is raised again. ``should_stop``
    (polled every :data:`STOP_POLL_S`): true before the start gives a ``not run`` record
    (nothing started, no folder made), true later stops the child with SIGTERM (it writes
    its folder, status ``interrupted``).
    """
    if should_stop is not None and should_stop():
        return not_run_record(spec)
    children = children or _Children()
    if children.stopping:
        raise KeyboardInterrupt("stopped before this run started")
    os.makedirs(spec.out, exist_ok=True)
    fh = open(os.path.join(spec.out, "log.txt"), "w") if capture else None
    try:
        popen = dict(stdout=fh, stderr=subprocess.STDOUT) if capture else {}
        proc = children.start(spec.process_args(), env=env, **popen)
        if proc is None:  # the batch is stopping
            raise KeyboardInterrupt("stopped before this run started")
        try:
            try:
                returncode = _wait(proc, should_stop)
            except KeyboardInterrupt:
                children.stop(_stop_signal())
                with signals.held("the running run writes its folder first"):  # (any number of further signals)
                    returncode = proc.wait()
                    children.stopped.append(_record(spec, returncode))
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
        #: records of the runs that were running when the batch stopped (each written, or an error)
        self.stopped_records: list[dict] = []

    def run(self, specs: list[RunSpec]) -> Iterator[dict]:
        """Yield each spec's record as it finishes (any order with ``jobs > 1``).

        Stopped (a KeyboardInterrupt, or the consumer closing the iterator): no new run
        starts, each running child gets the signal, and the pool waits for all of them to
        write their folders, however many signals come meanwhile (:func:`harness.signals.held`);
        their records are in :attr:`stopped_records`."""
        register_runs(specs)
        children = _Children()
        self.stopped_records = children.stopped
        if self.jobs == 1:
            for s in specs:
                yield execute(s, self.capture, children=children)
                if stop_requested() is not None:  # a signal between two runs: the batch stops too
                    raise KeyboardInterrupt(f"signal {stop_requested()}")
            return
        env = {**os.environ, **ONE_THREAD}
        pool = ThreadPoolExecutor(max(1, min(self.jobs, len(specs))))
        futures = [pool.submit(execute, s, self.capture, env, children) for s in specs]
        yielded: set = set()
        try:
            for f in as_completed(futures):
                try:
                    rec = f.result()
                except KeyboardInterrupt:  # (a run not started because the batch stops)
                    continue
                yielded.add(f)
                yield rec
        except BaseException:
            with signals.held("the running runs write their folders first"):
                children.stop(_stop_signal())  # each running child writes its folder, then the pool closes
                for f in futures:
                    f.cancel()
                pool.shutdown(wait=True, cancel_futures=True)
                for f in futures:  # the runs that ended while the batch stopped
                    if f in yielded or f.cancelled() or not f.done() or f.exception() is not None:
                        continue
                    children.stopped.append(f.result())
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)

    def close(self) -> None:
        pass


class RayPool:
    """Runs specs as Ray tasks, one CPU each (each task runs the script as a child process).

    Args:
        address: None for a Ray instance started on this machine with ``jobs`` CPUs
            (Ray 2.x dropped the old serial ``local_mode``; this is what ``ray.init()``
            without an address does), bound to the loopback interface only, no dashboard; or
            the address of a running cluster (``"auto"``, ``"ray://host:10001"``,
            ``"host:6379"``), which must answer within :data:`CONNECT_TIMEOUT_S`.
        jobs: CPUs of the local instance (None: all).

    Raises:
        RuntimeError: Ray is not installed, the address does not answer, or the local
            instance listens on another interface than loopback (it is shut down again).

    Stopping (a KeyboardInterrupt while :meth:`run` waits): a stop file is made next to the
    run folders (``<parent>/.stop-<pid>``; the tasks look for it every :data:`STOP_POLL_S`:
    a file, not a Ray call, since a task blocked in ``ray.get`` lends its CPU to the next
    task); running tasks send SIGTERM to their child, which writes its folder
    (``interrupted``), tasks not started return ``not run`` records; :meth:`run` waits for all
    of them (:data:`STOP_WAIT_S` at most), keeps their records in ``stopped_records`` and
    re-raises. On a cluster the run folders (and so the stop file) must be on a file system
    the nodes share, as for resuming a batch.
    """

    def __init__(self, address: str | None = None, jobs: int | None = None) -> None:
        if address is not None:
            check_ray_address(address)
        else:  # the node's address is loopback: its servers listen there only
            os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
        try:
            import ray
        except ImportError:
            raise RuntimeError("--ray needs Ray: pip install 'stepwise[ray]' (or pip install ray)") from None
        self.ray = ray
        self.stopped_records: list[dict] = []
        kwargs = dict(ignore_reinit_error=True, include_dashboard=False, log_to_driver=False,
                      logging_level=logging.ERROR, runtime_env={"env_vars": dict(ONE_THREAD)})
        handlers = _current_signal_handlers()  # ray.init installs its own SIGTERM handler: ours stay
        try:
            if address is None:
                with contextlib.suppress(ImportError, AttributeError):
                    from ray._private import ray_constants

                    ray_constants.ENABLE_RAY_CLUSTER = False  # (if Ray was imported before the variable was set)
                ray.init(num_cpus=jobs, _node_ip_address="127.0.0.1", **kwargs)
                self._check_private()
            else:
                ray.init(address=address, **kwargs)
        finally:
            _restore_signal_handlers(handlers)
        self._task = ray.remote(num_cpus=1)(_ray_execute)

    def _check_private(self) -> None:
        """Refuse a local instance whose processes listen beyond loopback (Linux: /proc)."""
        sockets = listening_sockets(os.getpid())
        if sockets is None:
            log.warning("cannot list the sockets of the local Ray instance here (no /proc): not checked")
            return
        public = [(name, ip, port) for _, name, ip, port in sockets if not _is_loopback(ip)]
        if public:
            self.ray.shutdown()
            name, ip, port = public[0]
            raise RuntimeError(f"the local Ray instance listens beyond loopback ({name} on {ip}:{port}, "
                               f"{len(public)} socket(s)); Ray {self.ray.__version__} cannot run privately here, "
                               "so it was shut down")

    def run(self, specs: list[RunSpec]) -> Iterator[dict]:
        if not specs:
            return
        ray = self.ray
        cwd = os.getcwd()
        stop_path = os.path.join(os.path.dirname(os.path.abspath(specs[0].out)), f".stop-{os.getpid()}")
        os.makedirs(os.path.dirname(stop_path), exist_ok=True)
        discard(stop_path)
        register_runs(specs)
        pending = [self._task.remote(s, cwd, stop_path) for s in specs]
        try:
            while pending:  # (a timeout, so that a signal is taken within a second)
                done, pending = ray.wait(pending, num_returns=1, timeout=1.0)
                if done:
                    yield ray.get(done[0])
        except BaseException:  # a signal (KeyboardInterrupt) or the consumer stopped: stop, wait, keep
            if pending:
                with signals.held("the running Ray tasks write their runs' folders first"):
                    self._stop_tasks(pending, stop_path)
            raise
        finally:
            discard(stop_path)

    def _stop_tasks(self, pending: list, stop_path: str) -> None:
        """Make the stop file and wait for the pending tasks: each writes its run or returns ``not run``."""
        ray = self.ray
        log.warning("stopping the batch: %d Ray task(s) write their runs' folders first", len(pending))
        with open(stop_path, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        ready, left = ray.wait(pending, num_returns=len(pending), timeout=STOP_WAIT_S)
        for ref in ready:
            try:
                self.stopped_records.append(ray.get(ref))
            except Exception as err:  # noqa: BLE001 - a task that died: its run's folder tells
                log.error("a Ray task failed while stopping: %s", err)
        if left:
            log.error("%d Ray task(s) did not finish within %g s of the stop", len(left), STOP_WAIT_S)

    def close(self) -> None:
        self.ray.shutdown()


def open_ray_pool(address: str | None, jobs: int | None) -> RayPool:
    """A :class:`RayPool`, or a one-line refusal (exit 2) naming the address when Ray cannot
    start there (an address that answers TCP but is no Ray cluster, a local instance that
    listens beyond loopback): the scripts call it before they make any folder."""
    try:
        return RayPool(address, jobs)
    except KeyboardInterrupt:
        raise
    except Exception as err:  # noqa: BLE001 - Ray raises many kinds here: one line for each
        first = (str(err).strip().splitlines() or [type(err).__name__])[0][:300]
        where = f"--ray {address}" if address else "--ray (a Ray instance on this machine)"
        refuse(f"{where}: Ray does not start there ({type(err).__name__}: {first})")
        raise  # (refuse exits)


def _ray_execute(spec: RunSpec, cwd: str, stop_path: str) -> dict:
    """A Ray task: :func:`execute` from the driver's working folder (relative paths hold),
    stopping once the batch's stop file exists."""
    os.chdir(cwd)
    return execute(spec, True, {**os.environ, **ONE_THREAD}, should_stop=lambda: os.path.exists(stop_path))


_current_signal_handlers = signals.current
_restore_signal_handlers = signals.restore


def _is_loopback(ip: str) -> bool:
    try:
        addr = ipaddress.ip_address(ip)
    except ValueError:
        return False
    if isinstance(addr, ipaddress.IPv6Address) and addr.ipv4_mapped is not None:
        addr = addr.ipv4_mapped
    return addr.is_loopback


def check_ray_address(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Raise RuntimeError (one line) unless ``address`` (``host:port``, ``ray://host:port``, or
    ``auto``: ``$RAY_ADDRESS`` or the instance ``ray start`` recorded on this machine) accepts a
    TCP connection within ``timeout_s``."""
    if address == "auto":
        found = os.environ.get("RAY_ADDRESS") or _recorded_ray_address()
        if not found:
            raise RuntimeError("--ray auto: no Ray instance is recorded on this machine (start one with "
                               "'ray start --head', or give its address; --ray alone starts a private one)")
        try:
            check_ray_address(found, timeout_s)
        except RuntimeError as err:
            raise RuntimeError(f"--ray auto ({found}): {str(err).split(': ', 1)[1]}") from None
        return
    hostport = address.split("://", 1)[1] if "://" in address else address
    host, sep, port = hostport.rstrip("/").rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536 or not host:
        raise RuntimeError(f"--ray {address!r}: expected HOST:PORT, ray://HOST:PORT or auto")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s) as conn:
            speaks = _speaks_grpc(conn)
    except OSError as err:
        why = f"no answer within {timeout_s:g} s" if isinstance(err, socket.timeout) else (err.strerror or str(err))
        raise RuntimeError(f"--ray {address}: no Ray cluster answers there ({why})") from None
    if not speaks:  # (ray.init would retry its GCS connection for minutes)
        raise RuntimeError(f"--ray {address}: no Ray cluster answers there (the port accepts TCP but does not "
                           "speak gRPC, as Ray's GCS and client servers do)")


#: HTTP/2's client connection preface and an empty SETTINGS frame (RFC 9113, 3.4 and 6.5)
_H2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _speaks_grpc(conn: socket.socket) -> bool:
    """Whether the server on ``conn`` answers HTTP/2's preface with a SETTINGS frame (a gRPC
    server does at once; its 9-byte frame header has type 4 at byte 3)."""
    try:
        conn.sendall(_H2_PREFACE)
        head = b""
        while len(head) < 9:
            chunk = conn.recv(9 - len(head))
            if not chunk:
                break
            head += chunk
    except OSError:
        return False
    return len(head) == 9 and head[3] == 4


def _recorded_ray_address() -> str | None:
    """The address of the Ray instance ``ray start`` recorded on this machine (None: none)."""
    path = os.path.join(os.environ.get("RAY_TMPDIR", "/tmp"), "ray", "ray_current_cluster")
    try:
        with open(path) as fh:
            return fh.read().strip() or None
    except OSError:
        return None


def _process_tree(root: int) -> list[int]:
    """``root`` and its descendants (from /proc)."""
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    stat = fh.read()
                children.setdefault(int(stat[stat.rindex(")") + 2:].split()[1]), []).append(int(d))
            except (OSError, ValueError, IndexError):
                continue
    tree, todo = [], [root]
    while todo:
        pid = todo.pop()
        tree.append(pid)
        todo += children.get(pid, [])
    return tree


def _listening_by_inode() -> dict[str, tuple[str, int]]:
    """Listening TCP sockets of this machine by inode: (address, port), from /proc/net/tcp{,6}."""
    out = {}
    for family, path in ((socket.AF_INET, "/proc/net/tcp"), (socket.AF_INET6, "/proc/net/tcp6")):
        try:
            with open(path) as fh:
                lines = fh.readlines()[1:]
        except OSError:
            continue
        for line in lines:
            f = line.split()
            if len(f) < 10 or f[3] != "0A":  # TCP_LISTEN
                continue
            hex_ip, hex_port = f[1].split(":")
            raw = bytes.fromhex(hex_ip)
            raw = b"".join(raw[i:i + 4][::-1] for i in range(0, len(raw), 4))  # host-order 32-bit words
            out[f[9]] = (socket.inet_ntop(family, raw), int(hex_port, 16))
    return out


def listening_sockets(root: int) -> list[tuple[int, str, str, int]] | None:
    """The TCP sockets listening in process ``root`` and its descendants: (pid, process name,
    address, port) each; None where there is no /proc to read them from."""
    if not os.path.isfile("/proc/net/tcp"):
        return None
    listening = _listening_by_inode()
    found = []
    for pid in _process_tree(root):
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            with open(f"/proc/{pid}/comm") as fh:
                name = fh.read().strip()
        except OSError:
            continue
        for fd in fds:
            try:
                link = os.readlink(f"/proc/{pid}/fd/{fd}")
            except OSError:
                continue
            if link.startswith("socket:[") and link[8:-1] in listening:
                found.append((pid, name, *listening[link[8:-1]]))
    return found


# ---------------------------------------------------------------------- batch folders and their manifest


def code_version() -> str:
    """This code's version: the package version and, in a git checkout, its commit."""
    try:
        from importlib.metadata import version

        base = version("stepwise")
    except Exception:  # noqa: BLE001 - not installed as a distribution
        base = "unknown"
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if os.path.exists(os.path.join(repo, ".git")):
        try:
            sha = subprocess.run(["git", "-C", repo, "rev-parse", "HEAD"], capture_output=True, text=True,
                                 timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            sha = ""
        if sha:
            return f"{base}+g{sha[:12]}"
    return base


def file_digest(path: str) -> str:
    """SHA-256 of a file's content (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(out: str) -> dict | None:
    """The manifest of the batch folder ``out`` (None: not a batch folder, or not readable)."""
    try:
        with open(os.path.join(out, MANIFEST)) as fh:
            manifest = json.load(fh)
    except (OSError, ValueError):
        return None
    return manifest if isinstance(manifest, dict) and isinstance(manifest.get("options"), dict) else None


def _short(value) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return text if len(text) <= 40 else text[:37] + "..."


def manifest_differences(old: dict, new: dict) -> list[str]:
    """The run-shaping options that differ, ``name: then -> now`` each (sorted by name)."""
    keys = sorted(set(old) | set(new))
    return [f"{k}: {_short(old.get(k))} -> {_short(new.get(k))}" for k in keys if old.get(k) != new.get(k)]


def _non_empty(path: str) -> bool:
    if os.path.isdir(path):
        return any(not name.startswith(".") for name in os.listdir(path))
    return os.path.exists(path)


def _inside(out: str, rel: str) -> str | None:
    """``out/rel`` if ``rel`` is a plain relative path that stays inside ``out`` (a manifest
    naming ``..``, an absolute path or a link out is never followed), else None."""
    if not isinstance(rel, str) or not rel or os.path.isabs(rel) or ".." in rel.replace("\\", "/").split("/"):
        return None
    path = os.path.join(out, rel)
    real_out = os.path.realpath(out)
    parent = os.path.realpath(os.path.dirname(path))
    if parent != real_out and not parent.startswith(real_out + os.sep):
        return None
    return path


def _ours_in_run_folder(name: str) -> bool:
    """A file a run of ours writes in its folder: its results, lock and log, and the
    temporary files of an atomic write (``<name>.tmp<pid>-<thread>.<ext>``)."""
    root = name.split(".tmp", 1)[0]
    return name in RESULT_FILES or name in RUN_OWN_FILES or (".tmp" in name and any(
        f.startswith(root + ".") for f in RESULT_FILES))


def _remove_run_folder(path: str) -> list[str]:
    """Remove the files a run of ours wrote in ``path``, then the folder if that empties it;
    return what is left there (nothing of ours)."""
    if os.path.islink(path) or not os.path.isdir(path):
        return []
    return _remove_owned(path, lambda name, f: _ours_in_run_folder(name) and (os.path.isfile(f) or os.path.islink(f)))


def _remove_listed_file(path: str) -> list[str]:
    """Remove a file the manifest lists; a listed folder (``figures``): its ``.png`` and
    ``.json`` files, then the folder if that empties it. Return what is left there."""
    if os.path.islink(path) or os.path.isfile(path):
        os.remove(path)
        return []
    if not os.path.isdir(path):
        return []
    return _remove_owned(path, lambda name, f: os.path.isfile(f) and name.endswith((".png", ".json")))


def _remove_owned(folder: str, owned) -> list[str]:
    """Remove the entries of ``folder`` for which ``owned(name, path)`` holds, then the folder
    if that empties it; return the names left there."""
    left = []
    for name in os.listdir(folder):
        f = os.path.join(folder, name)
        if owned(name, f):
            os.remove(f)
        else:
            left.append(name)
    if not left:
        os.rmdir(folder)
    return left


def _prune_empty(out: str, path: str) -> None:
    """Remove the empty folders from ``path`` up to (not including) ``out``."""
    out = os.path.abspath(out)
    path = os.path.abspath(path)
    while path != out and path.startswith(out + os.sep):
        try:
            os.rmdir(path)
        except OSError:
            return
        path = os.path.dirname(path)


def _busy_runs(out: str, owned: list[str]) -> list[str]:
    """Run folders under ``owned`` (and ``owned`` itself) that another process writes now."""
    busy = []
    for rel in owned:
        path = os.path.join(out, rel)
        candidates = [path] + ([os.path.join(path, d) for d in os.listdir(path)] if os.path.isdir(path) else [])
        busy += [c for c in candidates if os.path.isdir(c) and folder_in_use(c)]
    return busy


def remove_batch(out: str, manifest: dict) -> list[str]:
    """``--overwrite`` of a batch folder: remove what its manifest lists as the batch's own
    and nothing else: each run folder in ``runs`` (the files a run of ours writes there),
    each file in ``files`` (its report, figures, summary), the manifest itself, and the
    folders this empties. Return the paths left because something not ours is in them."""
    left = []
    for rel in manifest.get("runs") or []:
        path = _inside(out, rel)
        if path is None:
            continue
        if _remove_run_folder(path):
            left.append(rel)
        else:
            _prune_empty(out, os.path.dirname(path))
    for rel in [*(manifest.get("files") or []), MANIFEST]:
        path = _inside(out, rel)
        if path is not None and _remove_listed_file(path):
            left.append(rel)
    return left


def register_runs(specs: Iterable[RunSpec]) -> None:
    """Record the run folders of ``specs`` in the manifest of the batch folder they are in
    (``runs``, relative paths): what ``--overwrite`` of that batch may remove. A spec in no
    batch folder (none of its parents up to four levels holds a manifest) is recorded nowhere."""
    by_batch: dict[str, set[str]] = {}
    for spec in specs:
        path = os.path.abspath(spec.out)
        parent = os.path.dirname(path)
        for _ in range(4):
            if os.path.isfile(os.path.join(parent, MANIFEST)):
                by_batch.setdefault(parent, set()).add(os.path.relpath(path, parent))
                break
            parent = os.path.dirname(parent)
    for folder, rels in by_batch.items():
        manifest = read_manifest(folder)
        if manifest is None:
            continue
        known = list(manifest.get("runs") or [])
        new = sorted(rels - set(known))
        if new:
            manifest["runs"] = known + new
            write_json(os.path.join(folder, MANIFEST), manifest)


def open_batch(args, kind: str, options: dict, extent: dict | None = None, owned: Iterable[str] = ("runs",),
               extra: Iterable[str] = ("report.json",)) -> str:
    """Take the batch folder ``args.out`` (or a new default one), check it against this
    command and write its manifest; return the folder (locked for this process).

    Args:
        args: ``out``, ``overwrite``, ``example`` (as :func:`harness.results.run_dir`).
        kind: the batch's kind (``sweep``, ``experiment``); a folder of another kind is refused
            (with ``--overwrite``: emptied of what its manifest lists).
        options: the run-shaping options (JSON-ready; content hashes of files, the code
            version): a folder made with other options is refused (one line naming the
            differences, exit 2), or with ``--overwrite`` emptied of what its manifest lists
            and started afresh.
        extent: what the batch covers and may grow by (e.g. plants, controllers): recorded,
            merged over resumes, never compared.
        owned: paths inside the folder the batch writes its runs to; a folder without a
            manifest holding any of them (or results) is no batch and is refused, with or
            without ``--overwrite`` (nothing says what in it is ours).
        extra: further files of the batch (its report), listed in the manifest as its own.

    The manifest lists what the batch writes: ``files`` (``extra`` and its summary,
    time series and plot) and ``runs`` (each run folder, as the pools start them:
    :func:`register_runs`); ``--overwrite`` removes those and nothing else (:func:`remove_batch`).
    A manifest that lists no ``runs`` (an older one) is refused for ``--overwrite``. A run
    folder under ``owned`` that another process writes now (a batch killed with SIGKILL leaves
    its running runs going) is refused too.
    """
    owned, extra = list(owned), list(extra)
    out = run_dir(args, batch=True)
    old = read_manifest(out)
    overwrite = bool(getattr(args, "overwrite", False))

    def refused(message: str) -> None:
        release_folder(out)
        refuse(message)

    if old is None and os.path.exists(os.path.join(out, MANIFEST)):
        refused(f"--out {out!r}: its {MANIFEST} is no manifest of ours (not a JSON object with options); "
                "choose another folder")
    busy = _busy_runs(out, owned)
    if busy:
        refused(f"--out {out!r}: its run {os.path.relpath(busy[0], out)!r} is being written by another process now "
                "(a batch stopped by SIGKILL leaves its runs going); wait for it or stop it")
    if old is None:
        held = [rel for rel in owned if _non_empty(os.path.join(out, rel))]
        held += [f for f in RESULT_FILES if os.path.exists(os.path.join(out, f))]
        if held:
            what = "results" if all(h in RESULT_FILES for h in held) else "run folders"
            refused(f"--out {out!r} already holds {what} ({', '.join(held)}) but no {MANIFEST}: no {kind} of ours "
                    f"wrote them, so nothing there is removed, with or without --overwrite; choose another folder")
    elif overwrite:
        if not isinstance(old.get("runs"), list):
            refused(f"--out {out!r}: its {MANIFEST} (an older one) lists no run folders, so --overwrite cannot tell "
                    "which are the batch's; remove the folder yourself or choose another")
        left = remove_batch(out, old)
        if left:
            log.warning("--overwrite: kept %s in %s (files there are not the batch's)", ", ".join(left[:5]), out)
        old = None
    elif old.get("kind") != kind:
        refused(f"--out {out!r} is a {old.get('kind')} folder, not a {kind} one; choose another folder")
    else:
        diffs = manifest_differences(old["options"], options)
        if diffs:
            refused(f"--out {out!r} is a {kind} made with other run options ({'; '.join(diffs)}): resume it with "
                    "the same ones, choose another folder or add --overwrite")
    merged = _merge_extent((old or {}).get("extent") or {}, extent or {})
    now = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    files = list(dict.fromkeys([*((old or {}).get("files") or []), *extra, *RESULT_FILES]))
    manifest = {"kind": kind, "options": options, "extent": merged, "created": (old or {}).get("created", now),
                "updated": now, "command": [os.path.basename(sys.argv[0]), *sys.argv[1:]],
                "files": files, "runs": list((old or {}).get("runs") or [])}
    write_json(os.path.join(out, MANIFEST), manifest)
    if old is not None:
        log.info("resuming the %s in %s", kind, out)
    return out


def _merge_extent(old: dict, new: dict) -> dict:
    """Union of two extents (lists merged in order, other values from ``new``)."""
    merged = dict(old)
    for k, v in new.items():
        if isinstance(v, list) and isinstance(old.get(k), list):
            merged[k] = old[k] + [x for x in v if x not in old[k]]
        else:
            merged[k] = v
    return merged


def _run_argv(argv) -> list[str] | None:
    """A run's arguments without ``--out DIR`` and ``--overwrite`` (None: not a list of strings)."""
    if not isinstance(argv, list) or not all(isinstance(a, str) for a in argv):
        return None
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == "--out":
            skip = True
        elif a != "--overwrite" and not a.startswith("--out="):
            out.append(a)
    return out


def check_run(spec: RunSpec) -> tuple[dict | None, str]:
    """Whether the folder of ``spec`` holds that run, whole and finished: (its summary, "")
    or (None, why not). Besides :func:`harness.results.check_finished`, the summary's
    ``argv`` (what the run was started with) must be the spec's arguments."""
    summary, why = check_finished(spec.out)
    if summary is None:
        return None, why
    if "argv" in summary and _run_argv(summary["argv"]) != list(spec.argv):
        return None, "started with other options"
    return summary, ""


def finished_runs(specs: list[RunSpec]) -> tuple[dict[str, dict], list[str]]:
    """The runs of ``specs`` a resume keeps (re-checked: :func:`check_run`), by ``out``, and
    one line on each run folder it does not trust (damaged, unfinished or other options),
    which is run again."""
    done, rerun = {}, []
    for s in specs:
        summary, why = check_run(s)
        if summary is not None:
            done[s.out] = summary
        elif why != "not run":
            rerun.append(f"{os.path.basename(s.out)}: {why}")
    return done, rerun


def resume_line(n_done: int, n_all: int, rerun: list[str]) -> str | None:
    """The one line a resume logs: runs kept, to run, and those run again and why."""
    if not n_done and not rerun:
        return None
    line = f"resuming: {n_done} of {n_all} runs already finished, {n_all - n_done} to run"
    if rerun:
        shown = "; ".join(rerun[:3]) + (f"; and {len(rerun) - 3} more" if len(rerun) > 3 else "")
        line += f" ({len(rerun)} run again, not whole or not this batch's: {shown})"
    return line


def run_all(specs: Iterable[RunSpec], pool, progress: bool = True) -> list[dict]:
    """Run every spec not finished yet (resuming), through ``pool``; return all records.

    Records of finished runs are read back from their folders, each re-checked first
    (:func:`finished_runs`: whole, finished, started with the spec's arguments); the others
    run again, with one line saying which and why. ``progress`` shows a tqdm bar over runs
    when stderr is a terminal.
    A KeyboardInterrupt stops the pool and is re-raised after the records gathered so far
    are returned through the exception's ``records`` attribute.
    """
    specs = list(specs)
    register_runs(specs)
    records: list[dict] = []
    finished, rerun = finished_runs(specs)
    todo = []
    for s in specs:
        done = finished.get(s.out)
        if done is None:
            todo.append(s)
        else:
            records.append({**done, "labels": dict(s.labels), "out": s.out, "command": s.command()})
    line = resume_line(len(records), len(specs), rerun)
    if line:
        log.warning("%s", line)
    bar = None
    if progress:
        from tqdm import tqdm

        # (disable=None: a bar only on a terminal; a log file or a pipe gets no carriage returns)
        bar = tqdm(total=len(specs), initial=len(records), desc="runs", unit="run", disable=None)
    running = pool.run(todo)
    try:
        for rec in running:
            records.append(rec)
            if bar is not None:
                bar.set_postfix_str(f"{rec.get('status')}: {os.path.basename(rec['out'])}", refresh=False)
                bar.update(1)
    except KeyboardInterrupt as exc:
        exc.records = records  # type: ignore[attr-defined]
        raise
    finally:
        with signals.held("the running runs write their folders first"):
            close = getattr(running, "close", None)
            if close is not None:
                close()  # (a stop in this loop, not in the pool: the pool stops its runs and waits for them)
        if bar is not None:
            bar.close()
    return records
