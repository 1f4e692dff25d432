"""Live meshcat visualisation of stepwise runs (robot meshes plus planner internals).

>>> import viz
>>> viewer = viz.open_viewer(robot)            # doctest: +SKIP   (prints the address to open)
>>> if viewer:                                 # doctest: +SKIP   (None: no meshcat, run goes on)
...     viewer.update(t, q, com=com, contact_forces={"left-toe": (p, f)})
...     viewer.close()

:func:`open_viewer` prints exactly one line, on stdout, because the user has to read it: the
address to open (``meshcat: open http://127.0.0.1:7000/static/ (zmq tcp://127.0.0.1:6000)``),
or why there is no viewer (``meshcat: unavailable (...); running without the viewer``).
Everything else goes to :mod:`logging`.

``viz`` imports ``robots``' model objects, Pinocchio, meshcat and numpy (of stepwise's
packages only ``robots``); the examples open a viewer and :mod:`harness.episode` draws each
tick in it. meshcat itself is imported only by :func:`open_viewer`.
"""

from __future__ import annotations

import atexit
import logging
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .viewer import Viewer

__all__ = ["open_viewer", "Viewer"]

log = logging.getLogger(__name__)


def _say(line: str) -> None:
    print(line, flush=True)


def open_viewer(robot, target: str | None = "new", rate_hz: float = 30.0) -> "Viewer | None":
    """Open a live viewer of ``robot`` (a :class:`robots.RobotModel`), or None if meshcat cannot start.

    Args:
        robot: the model to draw (its description's visuals; body frames of ``robot.model``).
        target: ``"new"`` starts a meshcat server on 127.0.0.1 (stopped by :meth:`Viewer.close`
            or when this process ends); anything else is the ZMQ URL of a running server
            (e.g. ``tcp://127.0.0.1:6000``). ``None`` (the examples' ``--viz`` left out) means
            no viewer: None is returned and nothing is printed, so
            ``viz.open_viewer(robot, args.viz)`` is all an example needs.
        rate_hz: maximum drawing rate of :meth:`Viewer.update`, frames per wall-clock second.

    Returns:
        The viewer, with the robot's geometry loaded, or None (after printing why).
    """
    if target is None:
        return None
    server = None
    try:
        from meshcat.servers import zmqserver  # noqa: F401  (fails early if meshcat is broken)

        from .channel import Channel, probe
        from .server import start_server
        from .viewer import Viewer

        if target in ("", "new"):
            server = start_server()
            zmq_url = server.zmq_url
        else:
            zmq_url = target
        web_url, batch = probe(zmq_url)
        viewer = Viewer(robot, Channel(zmq_url, batch=batch), web_url, zmq_url, rate_hz=rate_hz, server=server)
        if not viewer.sync(timeout=30.0):
            raise RuntimeError(f"the meshcat server at {zmq_url} did not take the robot's geometry")
    except Exception as exc:  # the run must go on without a viewer
        if server is not None:
            server.stop()
        log.debug("meshcat failed to start", exc_info=True)
        _say(f"meshcat: unavailable ({type(exc).__name__}: {exc}); running without the viewer")
        return None
    if server is not None:
        atexit.register(viewer.close)
    _say(f"meshcat: open {web_url} (zmq {zmq_url})")
    return viewer


def __getattr__(name: str):
    if name == "Viewer":
        from .viewer import Viewer

        return Viewer
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
