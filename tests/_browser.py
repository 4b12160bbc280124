"""Headless Chromium driven over the DevTools protocol, for tests of the HTML pages.

Debian's ``chromium`` (``apt-get install chromium``; ``.ci/run`` installs it) is started
with the flags that work on a machine without network or GPU, a fresh profile folder
and ``--remote-debugging-port=0``; the port is read from ``DevToolsActivePort`` and one
page is driven through ``websocket-client``. Pages are served from a loopback HTTP
server, as a user opening the report from a web server would see them.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import http.server
import json
import os
import shutil
import subprocess
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--hide-scrollbars", "--mute-audio")

#: Waits for every image, then measures: which images loaded, the page's width, and
#: every element that sticks out of the viewport without a scrolling box to hold it.
CHECK_JS = r"""
(async () => {
  const imgs = Array.from(document.images);
  await Promise.all(imgs.map(i => i.complete ? null : new Promise(r => { i.onload = r; i.onerror = r; })));
  const W = document.documentElement.clientWidth;
  const clipped = el => {
    for (let p = el.parentElement; p && p !== document.body; p = p.parentElement) {
      const o = getComputedStyle(p).overflowX;
      if (o === 'auto' || o === 'scroll' || o === 'hidden') return p;
    }
    return null;
  };
  const name = el => el.tagName.toLowerCase() + (el.className ? '.' + el.className : '') +
                     ' "' + (el.textContent || '').trim().slice(0, 40) + '"';
  const over = [];
  for (const el of document.body.querySelectorAll('*')) {
    const r = el.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) continue;
    const box = clipped(el);
    const b = box ? box.getBoundingClientRect() : r;
    if (b.right > W + 1 || b.left < -1) over.push({element: name(box || el), right: b.right});
  }
  return {
    width: W,
    scrollWidth: document.documentElement.scrollWidth,
    images: imgs.map(i => ({src: i.getAttribute('src'), ok: i.complete && i.naturalWidth > 0,
                            naturalWidth: i.naturalWidth, shownWidth: i.getBoundingClientRect().width})),
    overflowing: over.slice(0, 20),
    title: document.title,
  };
})()
"""


def chromium_path() -> str | None:
    """The Chromium executable (``VIO_GYM_CHROMIUM``, else ``chromium`` on the PATH)."""
    return os.environ.get("VIO_GYM_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args: Any) -> None:
        pass


@contextlib.contextmanager
def serve(folder: Path):
    """A loopback HTTP server of ``folder``; yields its base URL."""
    handler = functools.partial(_Quiet, directory=str(folder))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


class Browser:
    """One headless Chromium with one page (use as a context manager)."""

    def __init__(self, profile: Path, width: int = 1280, height: int = 900) -> None:
        exe = chromium_path()
        if exe is None:
            raise RuntimeError("no chromium executable")
        self.profile = profile
        profile.mkdir(parents=True, exist_ok=True)
        self.width, self.height = width, height
        self.proc = subprocess.Popen(
            [exe, *FLAGS, f"--user-data-dir={profile}", "--remote-debugging-port=0",
             f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        self._id = 0
        self.ws = None

    def __enter__(self) -> Browser:
        import websocket

        port_file = self.profile / "DevToolsActivePort"
        deadline = time.monotonic() + 60.0
        while not port_file.is_file() or not port_file.read_text().strip():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError("chromium did not start its DevTools endpoint")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        targets = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30).read())
        page = next(t for t in targets if t.get("type") == "page")
        self.ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=60, suppress_origin=True)
        self.call("Page.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height,
                  deviceScaleFactor=1, mobile=False)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.ws is not None:
            self.ws.close()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()

    def call(self, method: str, **params: Any) -> dict:
        """Send one DevTools command and return its result (events in between are dropped)."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def wait_event(self, name: str) -> dict:
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("method") == name:
                return msg.get("params", {})

    def open(self, url: str) -> None:
        """Navigate and wait for the load event."""
        self.call("Page.navigate", url=url)
        self.wait_event("Page.loadEventFired")

    def check(self) -> dict:
        """:data:`CHECK_JS`'s measurements of the open page."""
        res = self.call("Runtime.evaluate", expression=CHECK_JS, awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"page check failed: {res['exceptionDetails']}")
        return res["result"]["value"]

    def screenshot(self, path: Path) -> Path:
        """A PNG of the whole page at the emulated width."""
        metrics = self.call("Page.getLayoutMetrics")
        size = metrics.get("cssContentSize") or metrics["contentSize"]
        clip = {"x": 0, "y": 0, "width": self.width, "height": min(float(size["height"]), 16000.0), "scale": 1}
        shot = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True, clip=clip)
        path.write_bytes(base64.b64decode(shot["data"]))
        return path
