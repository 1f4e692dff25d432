"""A buffered, pipelined command channel to a meshcat server.

meshcat's :class:`meshcat.Visualizer` sends each command on a ZMQ REQ socket and waits for
the server's reply before the next one: about 0.2 ms per command, ~8 ms for one frame of a
robot with 25 bodies plus markers, which would cost a 30 Hz viewer a quarter of the control
loop's time. :class:`Channel` speaks the same protocol on a DEALER socket instead, and never
waits:

* commands are buffered, and :meth:`Channel.flush` sends them; replies are collected later
  without blocking (:meth:`Channel.drain`);
* with a stepwise server (:mod:`viz.server`, which answers :data:`HELLO`), one flush is one
  ZMQ message (:data:`BATCH`, records framed by :func:`pack_batch`) that the server unpacks
  and hands, command by command, to meshcat's own handler; with a stock meshcat server each
  command is its own message ``[type, path, msgpack]`` (pipelined, one ``b"ok"`` each);
* the commands still unanswered are the back-pressure signal (:attr:`Channel.pending`): a
  viewer skips frames while the server lags, so a slow or dead server never stalls the
  simulation.

``set_transform``, the per-frame command, is packed by :func:`pack_set_transform` from a
cached prefix and the 16 matrix entries (bytes identical to meshcat's own lowering, see the
tests), ~20x faster than going through ``umsgpack``.
"""

from __future__ import annotations

import collections
import logging
import struct
import time

import numpy as np
import umsgpack
import zmq

log = logging.getLogger(__name__)

#: Seconds :func:`probe` waits for a server to answer.
CONNECT_TIMEOUT = 5.0
#: Request answered by a stepwise server with :data:`HELLO_REPLY` (a stock one answers an error).
HELLO = b"stepwise_hello"
HELLO_REPLY = b"stepwise_batch 1"
#: Command type of a batch: frames ``[BATCH, b"", records]``.
BATCH = b"stepwise_batch"

_RECORD = struct.Struct("!HHI")  # lengths of type, path, payload
_MORE = int(zmq.SNDMORE | zmq.NOBLOCK)
_LAST = int(zmq.NOBLOCK)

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


def pack_batch(commands: list[tuple[bytes, bytes, bytes]]) -> bytes:
    """One :data:`BATCH` payload: per command ``struct("!HHI")`` lengths, then type, path, payload."""
    parts = []
    for kind, path, payload in commands:
        parts += (_RECORD.pack(len(kind), len(path), len(payload)), kind, path, payload)
    return b"".join(parts)


def unpack_batch(data: bytes) -> list[tuple[bytes, bytes, bytes]]:
    """Inverse of :func:`pack_batch`."""
    out, i, n = [], 0, len(data)
    view = memoryview(data)
    while i < n:
        a, b, c = _RECORD.unpack_from(view, i)
        i += _RECORD.size
        out.append((bytes(view[i:i + a]), bytes(view[i + a:i + a + b]), bytes(view[i + a + b:i + a + b + c])))
        i += a + b + c
    return out


def probe(zmq_url: str, timeout: float | None = None) -> tuple[str, bool]:
    """Ask the meshcat server at ``zmq_url`` for its HTTP address and whether it takes batches.

    Raises:
        TimeoutError: no answer within ``timeout`` s (default :data:`CONNECT_TIMEOUT`).
    """
    timeout = CONNECT_TIMEOUT if timeout is None else timeout

    def ask(request: bytes) -> bytes:
        # a fresh REQ socket per question (meshcat itself reconnects after asking for the URL)
        socket = zmq.Context.instance().socket(zmq.REQ)
        socket.setsockopt(zmq.LINGER, 0)
        try:
            socket.connect(zmq_url)
            socket.send(request)
            if not socket.poll(int(timeout * 1000)):
                raise TimeoutError(f"no meshcat server answered at {zmq_url} within {timeout:g} s")
            return socket.recv()
        finally:
            socket.close()

    web_url = ask(b"url").decode("utf-8")
    return web_url, ask(HELLO) == HELLO_REPLY


def request_web_url(zmq_url: str, timeout: float | None = None) -> str:
    """HTTP address of the meshcat server at ``zmq_url`` (see :func:`probe`)."""
    return probe(zmq_url, timeout)[0]


class Channel:
    """Buffered meshcat commands to the server at ``zmq_url``, sent by :meth:`flush` without waiting.

    Args:
        batch: send each flush as one :data:`BATCH` message (the server must be a stepwise one).

    Attributes:
        pending: commands sent and not yet answered.
    """

    def __init__(self, zmq_url: str, batch: bool = False) -> None:
        self.zmq_url = zmq_url
        self.batch = batch
        self._socket = zmq.Context.instance().socket(zmq.DEALER)
        self._socket.setsockopt(zmq.LINGER, 0)
        self._socket.connect(zmq_url)
        self._buffer: list[tuple[bytes, bytes, bytes]] = []
        self._in_flight: collections.deque[int] = collections.deque()  # commands per unanswered request
        self.pending = 0

    # ------------------------------------------------------------------ buffering
    def send_raw(self, kind: str | bytes, path: str | bytes, payload: bytes) -> None:
        """Buffer one command (type, path, msgpack payload)."""
        self._buffer.append((kind if isinstance(kind, bytes) else kind.encode(),
                             path if isinstance(path, bytes) else path.encode(), payload))

    def send(self, command) -> None:
        """Buffer a :mod:`meshcat.commands` command (``SetObject``, ``SetProperty``, ``Delete``...)."""
        data = command.lower()
        self.send_raw(data["type"], data["path"], umsgpack.packb(data))

    def set_transform(self, prefix: bytes, path: str | bytes, matrix: np.ndarray) -> None:
        """Buffer ``set_transform`` of ``path`` to ``matrix`` (4, 4); ``prefix`` = ``transform_prefix(path)``."""
        self.send_raw(b"set_transform", path, pack_set_transform(prefix, matrix))

    def discard(self) -> None:
        """Drop the buffered commands."""
        self._buffer.clear()

    def flush(self) -> bool:
        """Send the buffered commands; False (all dropped) if ZMQ's queue is full."""
        if not self._buffer:
            return True
        commands, self._buffer = self._buffer, []
        if self.batch:
            return self._request((BATCH, b"", pack_batch(commands)), len(commands))
        sent = True
        for frames in commands:
            sent = self._request(frames, 1) and sent
        return sent

    def _request(self, frames: tuple[bytes, bytes, bytes], count: int) -> bool:
        # with plain int flags: pyzmq's send_multipart costs ~3x more; a multipart message is
        # queued whole or not at all
        send = self._socket.send
        try:
            send(b"", _MORE)
        except zmq.Again:
            return False
        send(frames[0], _MORE)
        send(frames[1], _MORE)
        send(frames[2], _LAST)
        self._in_flight.append(count)
        self.pending += count
        return True

    # ------------------------------------------------------------------ replies
    def drain(self) -> int:
        """Collect the replies that have arrived (never blocks); return :attr:`pending`."""
        while self._in_flight:
            try:
                self._socket.recv_multipart(flags=zmq.NOBLOCK)
            except zmq.Again:
                break
            self.pending -= self._in_flight.popleft()
        return self.pending

    def sync(self, timeout: float = 10.0) -> bool:
        """Flush, then wait until every command is answered; False if some are pending after ``timeout`` s."""
        self.flush()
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
