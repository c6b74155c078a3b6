"""Screenshot a web page in headless Chromium through the DevTools protocol (stdlib only).

Used to check that a recording opens in rerun's bundled web viewer with its blueprint
(docs/recordings.md). Not part of the package or of CI: it needs the Debian ``chromium``
package (``apt-get install -y chromium``).

    python viz/screenshot.py results/case1/case1.rrd docs/img/rerun-case1.png --wait 20 [--time 0.45]

serves the recording with the bundled viewer (:func:`vbcs_mb.view.serve`, i.e.
``rerun --serve-web`` on 127.0.0.1), opens it in headless
Chromium (WebGL2 on SwiftShader), waits ``--wait`` seconds of real time for the viewer to
load and render, and saves ``Page.captureScreenshot`` as PNG. A plain ``chromium
--screenshot`` returns before the viewer has drawn anything. ``--time T`` pauses the viewer
(space) and steps its time cursor with the keyboard (Shift+arrow 1 s, arrow 0.1 s), reading
the cursor's position off the time panel's scrubber until it is within 0.06 s of T: rerun
0.46 has no blueprint field for the cursor, and its web viewer ignores ``#when=`` on a
served stream.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--disable-background-networking", "--no-first-run", "--hide-scrollbars", "--mute-audio"]


class DevTools:
    """The smallest websocket client that speaks the DevTools protocol (text frames, client-masked)."""

    def __init__(self, ws_url: str, timeout=180.0):
        rest = ws_url.split("://", 1)[1]
        hostport, path = rest.split("/", 1)
        host, port = hostport.split(":")
        self.sock = socket.create_connection((host, int(port)), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET /{path} HTTP/1.1\r\nHost: {hostport}\r\nUpgrade: websocket\r\n"
                           f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                           "Sec-WebSocket-Version: 13\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += self.sock.recv(1)
        if b" 101 " not in head.split(b"\r\n")[0]:
            raise RuntimeError(f"websocket handshake failed: {head[:200]!r}")
        self.next_id = 0

    def _send(self, text: str) -> None:
        data = text.encode()
        n = len(data)
        header = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else
                                  bytes([0x80 | 126]) + struct.pack(">H", n) if n < 65536 else
                                  bytes([0x80 | 127]) + struct.pack(">Q", n))
        mask = os.urandom(4)
        self.sock.sendall(header + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))

    def _exact(self, n: int) -> bytes:
        buf = b""
        while len(buf) < n:
            chunk = self.sock.recv(n - len(buf))
            if not chunk:
                raise RuntimeError("DevTools connection closed")
            buf += chunk
        return buf

    def _recv(self) -> str:
        parts = []
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._exact(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._exact(8))[0]
            parts.append(self._exact(n))
            if b0 & 0x80:
                return b"".join(parts).decode()

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        self._send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            msg = json.loads(self._recv())
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]


def wait_http(url: str, timeout: float) -> bytes:
    end = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                return r.read()
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.3)


class Browser:
    """Headless Chromium on a throw-away profile, driven through the DevTools protocol.

    The profile is removed after Chromium has exited, ignoring files it is still writing (the
    clean-up race that once failed on "Directory not empty: 'Default'"); a PNG is always saved first.
    """

    def __init__(self, url: str, size=(1600, 1000), chromium="chromium", timeout=60.0):
        exe = shutil.which(chromium)
        if exe is None:
            raise RuntimeError(f"'{chromium}' not found (Debian: apt-get install -y chromium)")
        from vbcs_mb.view import free_port

        self.size, port = size, free_port()
        self.profile = tempfile.mkdtemp(prefix="vbcs-chromium-")
        self.proc = subprocess.Popen([exe, *CHROMIUM_FLAGS, f"--remote-debugging-port={port}",
                                      f"--user-data-dir={self.profile}", f"--window-size={size[0]},{size[1]}", url],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            targets = json.loads(wait_http(f"http://127.0.0.1:{port}/json", timeout))
            page = next(t for t in targets if t.get("type") == "page")
            self.dt = DevTools(page["webSocketDebuggerUrl"], timeout)
            self.dt.call("Emulation.setDeviceMetricsOverride", width=size[0], height=size[1], deviceScaleFactor=1,
                         mobile=False)
        except BaseException:
            self.close()
            raise

    def png(self) -> bytes:
        return base64.b64decode(self.dt.call("Page.captureScreenshot", format="png")["data"])

    def image(self):
        import io

        from PIL import Image

        return Image.open(io.BytesIO(self.png())).convert("RGB")

    def key(self, key: str, code: str, vk: int, modifiers=0, settle=0.6) -> None:
        for kind in ("keyDown", "keyUp"):
            self.dt.call("Input.dispatchKeyEvent", type=kind, key=key, code=code, windowsVirtualKeyCode=vk,
                         nativeVirtualKeyCode=vk, modifiers=modifiers, text=" " if key == " " and kind == "keyDown"
                         else "")
        time.sleep(settle)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def time_bar(im) -> tuple:
    """(y, x0, x1, cursor x or None) of the collapsed time panel's scrubber, found in the bottom 45 px."""
    w, h = im.size
    px = im.load()
    best = (0, None, None, None)
    for y in range(h - 45, h):
        run = 0
        for x in range(w + 1):  # the longest run of dark pixels in this row
            if x < w and sum(px[x, y]) < 150:
                run += 1
                continue
            if run > best[0] and run > w // 3:
                best = (run, y, x - run, x - 1)
            run = 0
    _, y, x0, x1 = best
    if y is None:
        return None, None, None, None
    cursor = None
    for yy in range(y - 12, y - 3):  # the cursor's triangle sits just above the bar
        dark = [x for x in range(x0, x1 + 1) if sum(px[x, yy]) < 150]
        if 1 <= len(dark) <= 7:
            cursor = sum(dark) / len(dark)
            break
    return y, x0, x1, cursor


def playing(im) -> bool:
    """Whether the viewer plays: its play/pause button, left of the time panel, is blue while playing."""
    y = time_bar(im)[0]
    if y is None:
        return False
    px = im.load()
    blue = sum(1 for x in range(15, 45) for yy in range(y - 11, y + 12)
               if px[x, yy][2] > 180 and px[x, yy][0] < 120)
    return blue > 100


def seek(browser, target: float, t_end: float, tolerance=0.06, steps=60) -> float | None:
    """Pause the viewer and step its time cursor (Shift+arrow: 1 s, arrow: 0.1 s in rerun 0.46) to ``target`` s
    on a timeline running 0..t_end; return where the cursor ended (read off the scrubber), None if not found.
    Each round reads the cursor once and presses every key the gap needs (from 1.21 s to 0.45 s: 8 arrows)."""
    for _ in range(3):  # pause: the viewer opens playing (and stays "playing" at the end of the data)
        if not playing(browser.image()):
            break
        browser.key(" ", "Space", 32)
    now, last, toggles = None, None, 0
    for _ in range(steps):
        _, x0, x1, cur = time_bar(browser.image())
        if cur is None:
            return None
        now = (cur - x0) / (x1 - x0) * t_end
        gap = target - now
        print(f"seek: cursor at {now:.2f} s, target {target:g} s", file=sys.stderr, flush=True)
        if abs(gap) <= tolerance:
            break
        if last is not None and abs(now - last) < 1e-3 and toggles < 3:
            browser.key(" ", "Space", 32)  # the cursor did not move: the viewer still plays (or follows the data)
            toggles += 1
        last = now
        right = gap > 0
        big = int(abs(gap))  # whole seconds with Shift, the rest in tenths: all the keys, then one capture
        small = max(0 if big else 1, int(round((abs(gap) - big) * 10)))  # (a capture can take a minute)
        for modifiers, n in ((8, big), (0, small)):
            for _ in range(n):
                browser.key("ArrowRight" if right else "ArrowLeft", "ArrowRight" if right else "ArrowLeft",
                            39 if right else 37, modifiers)
    return now


def recording_end(rrd) -> float:
    """The last sim_time (s) in a recording."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    t = 0.0
    for c in RrdReader(rrd).stream().filter(content="/timeseries/**", is_static=False).to_chunks():
        b = c.to_record_batch()
        if "sim_time" in b.schema.names and b.num_rows:
            t = max(t, float(b.column("sim_time").cast(pa.int64()).to_numpy().max()) * 1e-9)
    return t


def loaded(browser, timeout, every=8.0) -> bool:
    """Wait until the viewer has ingested its data: two captures ``every`` s apart that differ nowhere above the
    time panel (a viewer still loading redraws its plots as data arrives); False after ``timeout`` s."""
    import numpy as np

    end, last = time.monotonic() + timeout, None
    while time.monotonic() < end:
        im = np.asarray(browser.image(), dtype=np.int16)[:-60]
        if last is not None and last.shape == im.shape and np.abs(im - last).max(-1).mean() < 0.05:
            return True
        last = im
        time.sleep(every)
    print(f"screenshot: the viewer was still drawing after {timeout:g} s", file=sys.stderr, flush=True)
    return False


def screenshot(url: str, out, wait=15.0, size=(1600, 1000), chromium="chromium", at=None, t_end=None,
               timeout=60.0, settle=0.0) -> Path:
    """Open url in headless Chromium, wait ``wait`` s (real time), optionally seek to ``at`` s, save a PNG;
    ``timeout``: s per DevTools call (a screenshot of a busy software-rendered viewer can take a minute);
    ``settle``: up to this many s more until the viewer has stopped drawing new data (:func:`loaded`)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with Browser(url, size, chromium, timeout=timeout) as b:
        time.sleep(wait)
        print(f"loaded {wait:g} s; waiting for the time panel", file=sys.stderr, flush=True)
        end = time.monotonic() + 60.0
        while time_bar(b.image())[0] is None and time.monotonic() < end:  # still loading (a busy machine)
            time.sleep(2.0)
        if settle:
            loaded(b, settle)
        if at is not None:
            got = seek(b, at, t_end)
            print(f"time cursor at {got:.2f} s" if got is not None else "time cursor not found", file=sys.stderr)
            time.sleep(2.0)
        out.write_bytes(b.png())
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd", help="recording to open")
    ap.add_argument("png", help="screenshot to write")
    ap.add_argument("--wait", type=float, default=20.0, help="seconds to let the viewer load and draw (default 20)")
    ap.add_argument("--size", default="1600x1000", help="window size WxH (default 1600x1000)")
    ap.add_argument("--time", type=float, default=None, metavar="T",
                    help="show the recording at sim_time T s (paused; to 0.1 s)")
    ap.add_argument("--settle", type=float, default=0.0, metavar="S",
                    help="wait up to S s more until the viewer has stopped drawing new data (a loaded machine)")
    a = ap.parse_args(argv)
    import signal

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the clean-ups below: no orphaned server or browser
    from vbcs_mb.view import free_port, serve, stop

    server, url = serve(a.rrd, free_port(), free_port())
    try:
        w, h = (int(v) for v in a.size.split("x"))
        t_end = recording_end(a.rrd) if a.time is not None else None
        print(screenshot(url, a.png, a.wait, (w, h), at=a.time, t_end=t_end, settle=a.settle))
    finally:
        stop(server)
    return 0


if __name__ == "__main__":
    sys.exit(main())
