"""The on-disk cache of generated robot files: where it is, what keys an entry, and a lock.

An entry is a folder ``<cache_root>/<robot>-<key>/`` holding the generated MJCF and URDF and
``stand.json`` (the solved standing pose). The key hashes everything the files depend on:
the code of this package, the content *and location* of the robot's source files, the
location of every mesh the files refer to (they are referenced by absolute path, so another
environment with the same code gets its own entry instead of paths into this one), the
variant and the version of Pinocchio (which solves the stance). Entries are written through
temporary files renamed into place, ``stand.json`` last, while holding the entry's lock
(:class:`FileLock`), so concurrent first runs generate an entry once and a reader never sees
half a file. Light on purpose (no Pinocchio): ``import robots`` stays fast.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import time
from collections.abc import Iterable, Iterator

try:
    import fcntl
except ImportError:  # not POSIX: no inter-process lock (writes stay atomic)
    fcntl = None  # type: ignore[assignment]

_HERE = os.path.dirname(os.path.abspath(__file__))


def cache_root() -> str:
    """``$STEPWISE_CACHE`` or ``~/.cache/stepwise``."""
    return os.environ.get("STEPWISE_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "stepwise"))


def entry_key(sources: Iterable[str], meshes: Iterable[str], variant_repr: str, solver_version: str) -> str:
    """16 hex digits naming a cache entry (see the module docstring for what goes in)."""
    h = hashlib.sha256()
    for f in sorted(os.listdir(_HERE)):
        if f.endswith(".py"):
            with open(os.path.join(_HERE, f), "rb") as fh:
                h.update(f.encode() + b"\0" + fh.read())
    for s in sources:
        h.update(os.path.abspath(s).encode() + b"\0")
        with open(s, "rb") as fh:
            h.update(fh.read())
    for m in sorted(set(meshes)):
        h.update(b"mesh\0" + os.path.abspath(m).encode())
    h.update(variant_repr.encode() + b"\0" + solver_version.encode())
    return h.hexdigest()[:16]


def write_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file of this process renamed into place."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)


def read_stand(path: str, joints: Iterable[str]) -> tuple[dict[str, float], list[float]]:
    """``stand.json`` as (keyframe, base pose); ValueError saying what is wrong with it.

    Checks that it parses, names exactly ``joints``, and holds finite numbers (7 for the base).
    """
    try:
        with open(path) as fh:
            data = json.load(fh)
    except FileNotFoundError:
        raise ValueError("no stand.json") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"stand.json does not parse ({err})") from None
    if not isinstance(data, dict) or not isinstance(data.get("keyframe"), dict) or \
            not isinstance(data.get("base_pose"), list):
        raise ValueError("stand.json lacks keyframe or base_pose")
    keyframe, base = data["keyframe"], data["base_pose"]
    if set(keyframe) != set(joints):
        raise ValueError("stand.json names other joints than the robot's")
    values = list(keyframe.values()) + base
    if len(base) != 7 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                                 for x in values):
        raise ValueError("stand.json holds non-finite or missing numbers")
    return {k: float(v) for k, v in keyframe.items()}, [float(x) for x in base]


def file_differs(path: str, text: str) -> str | None:
    """Why the file at ``path`` is not ``text`` (missing, different), or None if it is."""
    try:
        with open(path) as fh:
            on_disk = fh.read()
    except FileNotFoundError:
        return f"no {os.path.basename(path)}"
    except (OSError, UnicodeDecodeError) as err:
        return f"{os.path.basename(path)} unreadable ({err})"
    if on_disk != text:
        return f"{os.path.basename(path)} damaged or stale ({len(on_disk)} of {len(text)} characters, different)"
    return None


class FileLock:
    """An exclusive inter-process lock on ``path`` (``flock``; a no-op where there is none).

    ``with FileLock(p, timeout=600): ...``; the lock goes with the process, so a crashed
    holder never leaves it stuck. TimeoutError after ``timeout`` seconds of waiting.
    """

    def __init__(self, path: str, timeout: float = 600.0) -> None:
        self.path, self.timeout = path, timeout
        self._fd: int | None = None

    def __enter__(self) -> "FileLock":
        os.makedirs(os.path.dirname(self.path) or ".", exist_ok=True)
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        if fcntl is None:
            return self
        deadline = time.monotonic() + self.timeout
        while True:
            try:
                fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return self
            except OSError:
                if time.monotonic() > deadline:
                    os.close(self._fd)
                    self._fd = None
                    raise TimeoutError(f"waited {self.timeout:g} s for the lock {self.path}") from None
                time.sleep(0.05)

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            os.close(self._fd)  # releases the flock
            self._fd = None


@contextlib.contextmanager
def locked(path: str, timeout: float = 600.0) -> Iterator[None]:
    """``with locked(path):`` - :class:`FileLock` as a function."""
    with FileLock(path, timeout):
        yield
