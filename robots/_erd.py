"""Locate the data of the installed ``example-robot-data`` distribution."""

from __future__ import annotations

import os
from importlib import metadata

INSTALL_HINT = "pip install example-robot-data"


def erd_robot_dir(name: str) -> str:
    """Absolute path of ``example-robot-data/robots/<name>``; clear error when missing."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise ModuleNotFoundError(
            f"example-robot-data is not installed; it provides the robot meshes and descriptions. "
            f"Install it with: {INSTALL_HINT}"
        ) from None
    for f in dist.files or []:
        parts = f.parts
        if "example-robot-data" in parts and "robots" in parts and name in parts:
            path = str(dist.locate_file(f))
            head = path.split(os.sep + name + os.sep)[0]
            return os.path.join(head, name)
    raise FileNotFoundError(f"example-robot-data is installed but has no robots/{name}; reinstall: {INSTALL_HINT}")
