"""Headless Chromium driven over the DevTools protocol, for screenshots of a meshcat page.

Why not ``chromium --screenshot --virtual-time-budget=...``: virtual time does not wait for
WebSocket traffic, so with a few MB of meshes the shot is sometimes taken with half the
robot loaded (seen here about one run in three). :class:`Chromium` instead opens the page,
polls the meshcat viewer's own message counter until the scene stops arriving, waits two
animation frames, and then captures the canvas. The protocol runs over
``--remote-debugging-pipe`` (file descriptors 3 and 4 of the child: NUL-terminated JSON), so
no debugging port is opened. WebGL is rendered in software (SwiftShader, ``--disable-gpu``).

    python -m viz.browser http://127.0.0.1:7000/static/ shot.png
"""

from __future__ import annotations

import base64
import json
import logging
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time
from typing import Any

log = logging.getLogger(__name__)

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--disable-background-networking", "--disable-component-update", "--no-first-run",
         "--no-default-browser-check", "--disable-extensions", "--disable-sync", "--hide-scrollbars",
         "--mute-audio", "--disable-dev-shm-usage", "--remote-debugging-pipe")

#: Page state: -1 until meshcat's viewer has an open WebSocket, then the messages it received.
_MESSAGES_JS = ("(typeof viewer !== 'undefined' && viewer.connection && viewer.connection.readyState === 1)"
                " ? viewer.num_messages_received : -1")
_TWO_FRAMES_JS = "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))"


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome binary (``$CHROMIUM`` first, then PATH), or None."""
    for name in (os.environ.get("CHROMIUM"), *CANDIDATES):
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


class BrowserError(RuntimeError):
    """Chromium failed, answered with an error, or did not answer in time."""


class Chromium:
    """One headless Chromium process with one page (use as a context manager).

    Args:
        size: viewport width, height in pixels.
        binary: Chromium to run (default :func:`find_chromium`).
        timeout: default limit of each wait, s.
    """

    def __init__(self, size: tuple[int, int] = (800, 600), binary: str | None = None, timeout: float = 30.0) -> None:
        binary = binary or find_chromium()
        if binary is None:
            raise FileNotFoundError("no chromium binary (install Debian's chromium or set $CHROMIUM)")
        self.timeout = timeout
        self._profile = tempfile.mkdtemp(prefix="stepwise-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()
        # the child must see them as fds 3 (commands in) and 4 (answers out); subprocess closes
        # the fds it was not asked to keep after preexec_fn runs, hence close_fds=False (the
        # other fds of this process are not inheritable, PEP 446)
        hi_r = fcntl_dup_high(to_child_r)
        hi_w = fcntl_dup_high(from_child_w)
        os.close(to_child_r)
        os.close(from_child_w)

        def child_fds() -> None:
            os.dup2(hi_r, 3)
            os.dup2(hi_w, 4)

        cmd = [binary, *FLAGS, f"--user-data-dir={self._profile}", f"--window-size={size[0]},{size[1]}", "about:blank"]
        self.proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, close_fds=False, preexec_fn=child_fds,
                                     start_new_session=True)
        os.close(hi_r)
        os.close(hi_w)
        self._buffer = b""
        self._next_id = 0
        self._session: str | None = None
        try:
            targets = self.call("Target.getTargets")["targetInfos"]
            page = next(t for t in targets if t["type"] == "page")
            self._session = self.call("Target.attachToTarget", targetId=page["targetId"], flatten=True)["sessionId"]
            self.call("Page.enable")
            self.call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1,
                      mobile=False)
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ protocol
    def call(self, method: str, timeout: float | None = None, **params: Any) -> dict:
        """Send one DevTools command and return its result (events in between are dropped)."""
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method, "params": params}
        if self._session is not None and not method.startswith("Target."):
            message["sessionId"] = self._session
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            reply = self._read(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise BrowserError(f"{method}: {reply['error']}")
                return reply.get("result", {})

    def _read(self, deadline: float) -> dict:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BrowserError("chromium did not answer in time")
            ready, _, _ = select.select([self._from_child], [], [], left)
            if ready:
                chunk = os.read(self._from_child, 1 << 20)
                if not chunk:
                    raise BrowserError(f"chromium closed the pipe (exit code {self.proc.poll()})")
                self._buffer += chunk
        raw, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(raw)

    def evaluate(self, expression: str, await_promise: bool = False, timeout: float | None = None) -> Any:
        """Value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", timeout=timeout, expression=expression, returnByValue=True,
                           awaitPromise=await_promise)
        if "exceptionDetails" in result:
            raise BrowserError(f"{expression!r} raised {result['exceptionDetails'].get('text')}")
        return result["result"].get("value")

    # ------------------------------------------------------------------ meshcat
    def open(self, url: str) -> None:
        """Navigate to ``url`` (no wait; see :meth:`wait_for_scene`)."""
        result = self.call("Page.navigate", url=url)
        if result.get("errorText"):
            raise BrowserError(f"cannot open {url}: {result['errorText']}")

    def wait_for_scene(self, quiet: float = 1.0, timeout: float | None = None, minimum: int = 1) -> int:
        """Wait until meshcat's page is connected and has received no message for ``quiet`` s.

        Returns:
            The number of messages the page received.
        """
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        last, since = None, time.monotonic()
        while True:
            count = self.evaluate(_MESSAGES_JS)
            now = time.monotonic()
            if count != last:
                last, since = count, now
            elif count is not None and count >= minimum and now - since >= quiet:
                self.evaluate(_TWO_FRAMES_JS, await_promise=True)
                return int(count)
            if now > deadline:
                raise BrowserError(f"meshcat scene still loading after the timeout (messages: {count})")
            time.sleep(0.1)

    def screenshot(self, path: str) -> None:
        """Save the page as a PNG."""
        data = self.call("Page.captureScreenshot", format="png")["data"]
        with open(path, "wb") as fh:
            fh.write(base64.b64decode(data))

    def close(self) -> None:
        """Stop Chromium (its whole process group) and remove the profile."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)
                self.proc.wait(5)
            except (subprocess.TimeoutExpired, ProcessLookupError):
                try:
                    os.killpg(self.proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.proc.wait(5)
        try:  # renderer and GPU children that outlived the browser process
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> "Chromium":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def fcntl_dup_high(fd: int) -> int:
    """Duplicate ``fd`` to a number above 4, so that dup2 onto 3 and 4 in the child cannot clobber it."""
    import fcntl

    return fcntl.fcntl(fd, fcntl.F_DUPFD, 10)


def screenshot(url: str, path: str, size: tuple[int, int] = (800, 600), timeout: float = 60.0) -> float:
    """Open ``url`` (a meshcat page) in headless Chromium, wait for its scene, save a PNG; return the seconds taken."""
    start = time.monotonic()
    with Chromium(size=size, timeout=timeout) as browser:
        browser.open(url)
        browser.wait_for_scene(timeout=timeout)
        browser.screenshot(path)
    return time.monotonic() - start


if __name__ == "__main__":
    import argparse

    p = argparse.ArgumentParser(description="Screenshot a meshcat page with headless Chromium")
    p.add_argument("url")
    p.add_argument("png")
    p.add_argument("--size", type=int, nargs=2, default=(800, 600), metavar=("W", "H"))
    a = p.parse_args()
    print(f"{a.png}: {screenshot(a.url, a.png, tuple(a.size)):.1f} s")
