"""A pipelined command channel to a meshcat server.

meshcat's :class:`meshcat.Visualizer` sends each command on a ZMQ REQ socket and waits for
the server's reply before the next one: about 0.2 ms per command, ~8 ms for one frame of a
robot with 27 bodies plus markers, which would cost a 30 Hz viewer a quarter of the control
loop's time. :class:`Channel` speaks the same protocol (frames ``[type, path, msgpack]``,
one ``b"ok"`` reply each) on a DEALER socket instead: commands are queued without waiting,
and replies are collected later without blocking. The number of commands still unanswered
is the back-pressure signal (:attr:`Channel.pending`): a viewer skips frames while the
server lags, so a slow or dead server never stalls the simulation.

``set_transform``, the per-frame command, is packed by :func:`pack_set_transform` from a
cached prefix and the 16 matrix entries (bytes identical to meshcat's own lowering, see the
tests), ~20x faster than going through ``umsgpack``.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import umsgpack
import zmq

log = logging.getLogger(__name__)

#: Seconds :func:`request_web_url` waits for a server to answer.
CONNECT_TIMEOUT = 5.0

#: msgpack float64 array element: marker byte 0xcb then the big-endian double.
_F64 = np.dtype([("tag", "u1"), ("value", ">f8")])


def transform_prefix(path: str) -> bytes:
    """msgpack bytes of ``{"type": "set_transform", "path": path, "matrix": [`` up to the 16 entries."""
    return (b"\x83" + umsgpack.packb("type") + umsgpack.packb("set_transform") + umsgpack.packb("path")
            + umsgpack.packb(path) + umsgpack.packb("matrix") + b"\xdc\x00\x10")


def pack_set_transform(prefix: bytes, matrix: np.ndarray) -> bytes:
    """msgpack payload of meshcat's ``SetTransform(matrix, path)`` (``prefix`` from :func:`transform_prefix`).

    Args:
        matrix: (4, 4) homogeneous transform (sent column-major, as three.js reads it).
    """
    entries = np.empty(16, dtype=_F64)
    entries["tag"] = 0xCB
    entries["value"] = np.asarray(matrix, dtype=float).T.reshape(16)
    return prefix + entries.tobytes()


def request_web_url(zmq_url: str, timeout: float | None = None) -> str:
    """Ask the meshcat server at ``zmq_url`` for its HTTP address.

    Raises:
        TimeoutError: no answer within ``timeout`` s (default :data:`CONNECT_TIMEOUT`).
    """
    timeout = CONNECT_TIMEOUT if timeout is None else timeout
    socket = zmq.Context.instance().socket(zmq.REQ)
    socket.setsockopt(zmq.LINGER, 0)
    try:
        socket.connect(zmq_url)
        socket.send(b"url")
        if not socket.poll(int(timeout * 1000)):
            raise TimeoutError(f"no meshcat server answered at {zmq_url} within {timeout:g} s")
        return socket.recv().decode("utf-8")
    finally:
        socket.close()


class Channel:
    """Send meshcat commands to the server at ``zmq_url`` without waiting for each reply.

    Attributes:
        pending: commands sent and not yet answered.
    """

    def __init__(self, zmq_url: str) -> None:
        self.zmq_url = zmq_url
        self._socket = zmq.Context.instance().socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.connect(zmq_url)
        self.pending = 0

    # ------------------------------------------------------------------ sending
    def send_raw(self, kind: str, path: str, payload: bytes) -> bool:
        """Queue one command; False (nothing sent) when ZMQ's queue is full."""
        try:
            self._socket.send_multipart([b"", kind.encode(), path.encode(), payload], flags=zmq.NOBLOCK)
        except zmq.Again:
            return False
        self.pending += 1
        return True

    def send(self, command) -> bool:
        """Queue a :mod:`meshcat.commands` command (``SetObject``, ``SetProperty``, ``Delete``...)."""
        data = command.lower()
        return self.send_raw(data["type"], data["path"], umsgpack.packb(data))

    def set_transform(self, prefix: bytes, path: str, matrix: np.ndarray) -> bool:
        """Queue ``set_transform`` of ``path`` to ``matrix`` (4, 4); ``prefix`` = ``transform_prefix(path)``."""
        return self.send_raw("set_transform", path, pack_set_transform(prefix, matrix))

    # ------------------------------------------------------------------ replies
    def drain(self) -> int:
        """Collect the replies that have arrived (never blocks); return :attr:`pending`."""
        while self.pending:
            try:
                self._socket.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                break
            self.pending -= 1
        return self.pending

    def sync(self, timeout: float = 10.0) -> bool:
        """Wait until every command is answered; False if some are still pending after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while self.drain():
            left = deadline - time.monotonic()
            if left <= 0 or not self._socket.poll(int(left * 1000) + 1):
                if self.drain():
                    log.warning("meshcat server at %s left %d commands unanswered after %g s",
                                self.zmq_url, self.pending, timeout)
                    return False
        return True

    def close(self) -> None:
        self._socket.close()
