"""Start meshcat's ZMQ/WebSocket server as a child process, bound to the loopback interface.

meshcat's own launcher (``meshcat.Visualizer()``) runs the same server
(:class:`meshcat.servers.zmqserver.ZMQWebSocketBridge`), but its HTTP server listens on
every interface and the child outlives a parent that is killed. This launcher

* binds both the ZMQ socket and the HTTP/WebSocket server to ``127.0.0.1`` (ports chosen by
  meshcat: the first free one from 6000 (ZMQ) and from 7000 (HTTP));
* stops the server when the process that started it is gone (it polls its parent id), so a
  killed simulation never leaves a server behind;
* keeps the child's output off pipes nobody reads (it goes to ``os.devnull`` once the two
  address lines are printed);
* takes, besides meshcat's own commands, a batch of them in one ZMQ message
  (:data:`viz.channel.BATCH`), each handed to meshcat's handler in order, with one reply.

Run as ``python -m viz.server --parent PID``; :func:`start_server` does that.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import subprocess
import sys
import time

log = logging.getLogger(__name__)

HOST = "127.0.0.1"


@dataclasses.dataclass
class ServerProcess:
    """A running meshcat server child.

    Attributes:
        proc: the child process.
        zmq_url: where visualizers connect, e.g. ``tcp://127.0.0.1:6000``.
        web_url: the page to open in a browser, e.g. ``http://127.0.0.1:7000/static/``.
    """

    proc: subprocess.Popen
    zmq_url: str
    web_url: str

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, timeout: float = 5.0) -> None:
        """Terminate the server (kill it if it has not exited within ``timeout`` s)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def start_server(timeout: float = 20.0) -> ServerProcess:
    """Start a loopback meshcat server and return once it printed its addresses.

    Raises:
        RuntimeError: the server exited, or printed no addresses within ``timeout`` s.
    """
    cmd = [sys.executable, "-u", "-m", "viz.server", "--parent", str(os.getpid())]
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + timeout
    urls: dict[str, str] = {}
    try:
        os.set_blocking(proc.stdout.fileno(), False)
        buffer = b""
        while len(urls) < 2:
            if proc.poll() is not None:
                raise RuntimeError(f"the meshcat server exited with code {proc.returncode}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the meshcat server printed no address within {timeout:g} s")
            chunk = proc.stdout.read() or b""
            buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                key, _, value = line.decode("utf-8", "replace").strip().partition("=")
                if key in ("zmq_url", "web_url"):
                    urls[key] = value
            if not chunk:
                time.sleep(0.02)
    except BaseException:
        proc.kill()
        proc.wait()
        raise
    log.debug("meshcat server pid %d: %s, %s", proc.pid, urls["zmq_url"], urls["web_url"])
    return ServerProcess(proc, urls["zmq_url"], urls["web_url"])


def _serve(parent: int) -> None:
    """Child side: run meshcat's bridge on loopback until the parent process is gone."""
    import tornado.ioloop
    from meshcat.servers import zmqserver

    from viz.channel import BATCH, HELLO, HELLO_REPLY, unpack_batch

    class _Mute:
        """Stands in for the REP socket while a batch runs: one reply per batch, not per command."""

        def send(self, *args, **kwargs) -> None:
            pass

    class LoopbackBridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address=self.host, **kw)
            return app

        def handle_zmq(self, frames):
            if frames[0] == HELLO:
                self.zmq_socket.send(HELLO_REPLY)
            elif frames[0] == BATCH and len(frames) == 3:
                socket, self.zmq_socket = self.zmq_socket, _Mute()
                try:
                    for command in unpack_batch(frames[2]):
                        super().handle_zmq(list(command))
                finally:
                    self.zmq_socket = socket
                socket.send(b"ok")
            else:
                super().handle_zmq(frames)

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)  # meshcat logs "Port in use" and every websocket open/close on stderr
    bridge = LoopbackBridge(host=HOST)
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    os.dup2(devnull, 1)

    def watch_parent() -> None:
        if os.getppid() != parent:
            tornado.ioloop.IOLoop.current().stop()

    tornado.ioloop.PeriodicCallback(watch_parent, 500).start()
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description="meshcat server bound to 127.0.0.1 (python -m viz.server)")
    p.add_argument("--parent", type=int, default=os.getppid(), help="stop when this process is gone")
    _serve(p.parse_args().parent)
