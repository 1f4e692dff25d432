"""Files written atomically: each goes to a temporary name next to it and is renamed into
place, so a reader never sees half a file (JSON with standard numbers only, compressed NPZ).
Imports nothing of ours."""

from __future__ import annotations

import contextlib
import json
import math
import os
import threading

import numpy as np


def temporary_path(path: str) -> str:
    """A temporary name next to ``path``, unique to this process and thread, same extension."""
    root, ext = os.path.splitext(path)
    return f"{root}.tmp{os.getpid()}-{threading.get_ident()}{ext}"


def discard(path: str) -> None:
    """Remove ``path`` if it exists."""
    with contextlib.suppress(FileNotFoundError):
        os.remove(path)


def write_npz(path: str, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` as a compressed NPZ, atomically (a temporary file renamed to ``path``)."""
    tmp = temporary_path(path)
    try:
        np.savez_compressed(tmp, **arrays)
        os.replace(tmp, path)
    finally:
        discard(tmp)


def jsonable(x):
    """JSON-ready copy of x; non-finite floats become None (standard JSON has no NaN)."""
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def write_json(path: str, data: dict) -> None:
    """Write ``data`` as standard JSON, atomically (a temporary file renamed into place)."""
    tmp = temporary_path(path)
    try:
        with open(tmp, "w") as fh:
            json.dump(jsonable(data), fh, indent=2, allow_nan=False)
        os.replace(tmp, path)
    finally:
        discard(tmp)
