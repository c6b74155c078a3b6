"""A live view's history, for viewers that join late: everything the live process has sent, kept in memory and
served over HTTP as one compact .rrd (``GET /history.rrd``).

Why: rerun's web viewer ingests about one message per rendered frame when it renders in software (a
headless or GPU-less browser: a few messages a second on a busy machine), and a live stream is many small
messages (one per entity every ``series_ms``: Case 2's hybrid test sends ~120 entities). Replaying that
backlog to a viewer that joins after 26 s of a 44 s test took longer than the test (measured: 1.6 s of
the test shown after 6 minutes). The snapshot holds the same data as one chunk per entity (the size of
the file recording's blocks), with the same recording id, so the viewer merges it with the live gRPC
stream into one recording: the history loads in seconds, then the stream continues it.

The gRPC server keeps only a short buffer (``LiveOptions.server_buffer``); the snapshot is taken one
``series_ms`` tick after it is asked for, so what the viewer gets from the two overlaps (duplicated rows
draw on top of each other) and leaves no gap.
"""

from __future__ import annotations

import threading
import time

import numpy as np

HISTORY_PATH = "/history.rrd"


class History:
    """What the live process sent: blocks of rows, side-view frames, the operator's series, the last status."""

    def __init__(self, layout, limits, recording_id):
        self.layout, self.limits, self.recording_id = layout, limits, recording_id
        self.lock = threading.Lock()
        self.blocks, self.frames, self.series = [], [], {}
        self.status = None
        self.ticks = 0  # live ticks sent so far (the snapshot waits for the next one)
        self.done = False  # the test is over: nothing more will come

    def block(self, t, rows) -> None:
        with self.lock:
            self.blocks.append((np.array(t, dtype=float), np.array(rows, dtype=float)))

    def geometry(self, t, rows, deck, surface) -> None:
        with self.lock:
            self.frames.append((np.array(t), np.array(rows), np.array(deck),
                                None if surface is None else np.array(surface)))

    def scalars(self, entity, t, S) -> None:
        with self.lock:
            self.series.setdefault(entity, []).append((np.array(t, dtype=float), np.array(S, dtype=float)))

    def tick(self) -> None:
        with self.lock:
            self.ticks += 1

    def wait_ticks(self, n=2, timeout=3.0) -> None:
        """Return once ``n`` more ticks have been sent (or after ``timeout`` s: a finished test sends none)."""
        with self.lock:
            goal = self.ticks + n
        end = time.monotonic() + timeout
        while time.monotonic() < end and not self.done:
            with self.lock:
                if self.ticks >= goal:
                    return
            time.sleep(0.05)

    def snapshot(self) -> bytes:
        """The history as .rrd bytes: the blueprint, the static data, then one send per entity."""
        from .blueprint import blueprint
        from .channels import ACC30
        from .monitor import OperatorPanel
        from .writer import RrdWriter

        with self.lock:
            blocks, frames = list(self.blocks), list(self.frames)
            series, status = {e: list(v) for e, v in self.series.items()}, self.status
        L = self.layout
        rec = RrdWriter.open_stream(L, self.recording_id)
        mem = rec.memory_recording()
        rec.send_blueprint(blueprint(L, live=True, limits=self.limits), make_active=False, make_default=True)
        writer = RrdWriter(None, L, rec=rec, live=True)
        writer.seen(ACC30, np.concatenate([p[1] for p in series.get(ACC30, [])] or [np.zeros(0)]))
        if blocks:
            writer.log_block(np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks]))
        if frames:
            surface = np.concatenate([f[3] for f in frames]) if frames[0][3] is not None else None
            writer.log_geometry(*(np.concatenate([f[i] for f in frames]) for i in range(3)), surface)
        writer.log_ideal()
        panel = OperatorPanel(L, rec)
        panel.set_limits(self.limits)
        for entity, parts in series.items():
            panel.send(entity, np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
        if status is not None:
            panel.show(status)
        if self.done:  # the whole test: the value axes fixed around it, as the live stream's last blueprint
            writer.send_blueprint(self.limits)
        rec.flush()
        data = mem.drain_as_bytes()
        rec.disconnect()
        return data


def serve(history, port: int):
    """Serve ``GET /history.rrd`` (the snapshot, CORS open: the web viewer's page is on another port) from a
    daemon thread on every interface; returns the server (``shutdown()`` stops it)."""
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Handler(BaseHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 (the http.server API)
            if self.path.split("?", 1)[0] != HISTORY_PATH:
                self.send_error(404)
                return
            history.wait_ticks()
            data = history.snapshot()
            self.send_response(200)
            self.send_header("Content-Type", "application/octet-stream")
            self.send_header("Content-Length", str(len(data)))
            self.send_header("Access-Control-Allow-Origin", "*")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *args):
            pass

    class Server(ThreadingHTTPServer):
        allow_reuse_address = True  # a restart on the same port at once (TIME_WAIT)
        daemon_threads = True

    server = Server(("0.0.0.0", port), Handler)
    threading.Thread(target=server.serve_forever, name="vbcs-live-history", daemon=True).start()
    return server
