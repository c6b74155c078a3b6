"""Watch a test as it runs: ``--rerun-live [HOST:PORT]`` on ``vbcs run`` and ``vbcs hybrid``.

The loop comes first. Per step it only copies its row (and, at 25 Hz, the deck shape) into a
shared-memory ring (:class:`Ring`): no pickling, no queue, no lock, never a wait. A child
process ("spawn") reads the ring every ``series_ms`` and sends what is new to rerun's gRPC
server (``serve_grpc``, served with the bundled web viewer as ``vbcs view`` does): the time
series in columns, the side view's frames, and what the operator needs at a glance (the
state of the test as text, the interlock margins, each actuator's tracking error with its
band, the link's round trip and held steps). If the child falls behind (a slow or busy
viewer, a loaded machine) the ring overwrites the oldest rows and the child skips them
(counted in the status); a viewer that disconnects or never connects only changes what the
server buffers (``server_memory_limit``, oldest data dropped). The test's numbers do not
depend on any of it (tests/test_live.py checks bit-identical results with a viewer killed
mid-test). The file recording (``--rerun FILE.rrd``) has its own writer and is unchanged.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

DEFAULT_ADDRESS = "127.0.0.1:9876"
DEFAULT_WEB_PORT = 9090


@dataclass(frozen=True)
class LiveOptions:
    """Where to serve (``host`` only names the printed address: rerun's server listens on every interface),
    the web viewer's port, how often the child sends time series (ms), at what rate (Hz: every step down
    to this; a web viewer rendering in software on a busy machine falls minutes behind at 1 kHz x 40
    entities), side-view frames (Hz), the ring's length (s)."""

    host: str = "127.0.0.1"
    port: int = 9876
    web_port: int = DEFAULT_WEB_PORT
    series_ms: float = 100.0
    series_hz: float = 200.0
    geometry_hz: float = 25.0
    ring_seconds: float = 8.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--rerun-live [HOST:PORT]`` and ``--rerun-live-web-port`` (for the CLI of run and hybrid)."""
    p.add_argument("--rerun-live", nargs="?", const=DEFAULT_ADDRESS, default=None, metavar="HOST:PORT",
                   help=f"watch the test live: serve it to rerun's web viewer (gRPC on HOST:PORT, default "
                        f"{DEFAULT_ADDRESS}) and print the address")
    p.add_argument("--rerun-live-web-port", type=int, default=DEFAULT_WEB_PORT, metavar="PORT",
                   help=f"HTTP port of the live web viewer (default {DEFAULT_WEB_PORT})")


def options_from_args(args) -> LiveOptions | None:
    """The LiveOptions of parsed arguments, or None without ``--rerun-live``; bad input raises VbcsError."""
    spec = getattr(args, "rerun_live", None)
    if spec is None:
        return None
    from ..errors import VbcsError

    host, _, port = spec.rpartition(":")
    try:
        port = int(port)
    except ValueError:
        raise VbcsError(f"--rerun-live: expected HOST:PORT (e.g. {DEFAULT_ADDRESS}), got {spec!r}") from None
    if not 0 < port < 65536 or not 0 < args.rerun_live_web_port < 65536 or port == args.rerun_live_web_port:
        raise VbcsError(f"--rerun-live: expected two different ports in 1..65535, got {port} and "
                        f"{args.rerun_live_web_port}")
    return LiveOptions(host or "127.0.0.1", port, args.rerun_live_web_port)


class Ring:
    """Rows of floats in shared memory: one writer (the loop), one reader (the live process).

    ``put`` writes the row, then the count (x86 and ARM64 keep this order for a reader that reads
    the count first); ``read`` copies what is new and drops what was overwritten meanwhile.
    """

    def __init__(self, width: int, capacity: int, name: str | None = None):
        import numpy as np
        from multiprocessing import shared_memory

        self.width, self.capacity = int(width), max(2, int(capacity))
        size = 8 * (2 + self.capacity * self.width)
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=size)
        self.owner = name is None
        self.head = np.ndarray((2,), dtype=np.int64, buffer=self.shm.buf)  # rows written, (unused)
        self.data = np.ndarray((self.capacity, self.width), dtype=np.float64, buffer=self.shm.buf, offset=16)
        if self.owner:
            self.head[:] = 0
        self.seen = 0  # reader side: rows consumed
        self.dropped = 0

    @property
    def name(self) -> str:
        return self.shm.name

    def put(self, row) -> None:
        n = int(self.head[0])
        self.data[n % self.capacity] = row
        self.head[0] = n + 1

    def read(self):
        """(rows new since the last read, in order; rows lost to overwriting this time)."""
        import numpy as np

        n = int(self.head[0])
        first = max(self.seen, n - self.capacity + 1)  # keep one slot of margin against the writer
        idx = np.arange(first, n) % self.capacity
        rows = self.data[idx].copy()
        after = int(self.head[0])
        torn = max(0, after - self.capacity + 1 - first)  # overwritten while copying
        lost = first - self.seen + torn
        self.seen, self.dropped = n, self.dropped + lost
        return rows[torn:], lost

    def close(self) -> None:
        self.head = self.data = None
        self.shm.close()
        if self.owner:
            self.shm.unlink()


class LiveView:
    """The parent's side: starts the live process, then ``on_step`` feeds the rings (see the module doc).

    ``layout`` is the file recording's :class:`~vbcs_mb.record.layout.Layout` (same entities and
    blueprint, plus the operator's views); ``limits`` from :func:`vbcs_mb.record.operator.limits`.
    Raises :class:`~vbcs_mb.record.writer.RecordingError` if the viewer cannot be served.
    """

    def __init__(self, options: LiveOptions, layout, limits=None, timeout=60.0):
        import multiprocessing as mp

        import numpy as np

        from .writer import RecordingError

        self.options, self.layout = options, layout
        for what, port in (("gRPC", options.port), ("web viewer", options.web_port)):
            if not _port_free(port):
                raise RecordingError(f"live rerun view: port {port} ({what}) is in use; choose another with "
                                     f"--rerun-live HOST:PORT / --rerun-live-web-port")
        v, dt = layout.view, layout.setup.dt
        nch = len(layout.channel_names)
        self.every = max(1, int(round(1.0 / (options.geometry_hz * dt))))
        self.rows = Ring(1 + nch + 2, options.ring_seconds / dt)
        self.geo = Ring(1 + nch + len(v.deck_x) + len(v.surface_x), options.ring_seconds * options.geometry_hz)
        self._row, self._frame, self._nd = np.zeros(self.rows.width), np.zeros(self.geo.width), len(v.deck_x)
        ctx = mp.get_context("spawn")
        self.msgs = ctx.Queue()
        self.back, child_end = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_live_main, name="vbcs-rerun-live", daemon=True,
                                args=(layout, options, limits or {}, self.rows.name, self.rows.width,
                                      self.rows.capacity, self.geo.name, self.geo.width, self.geo.capacity, self.msgs,
                                      child_end))
        self.proc.start()
        child_end.close()
        self.url = self.grpc = None
        self.driver = None
        self.closed = False
        end = time.monotonic() + timeout
        while self.url is None:
            if self.back.poll(0.2):
                msg = self._recv()
                if msg[0] == "error":
                    self._stop()
                    raise RecordingError(f"live rerun view failed to start: {msg[1]}")
                self.url, self.grpc = msg[1]["url"], msg[1]["grpc"]
            elif not self.proc.is_alive() or time.monotonic() > end:
                self._stop()
                raise RecordingError("live rerun view: its process did not start serving within "
                                     f"{timeout:g} s")

    def _recv(self):
        try:
            return self.back.recv()
        except (EOFError, OSError):
            return ("error", f"the live process ended (exit code {self.proc.exitcode})")

    def start(self, engine, driver=None, sample=None) -> None:
        """Bind to the engine (and hybrid driver); ``sample()`` gives the row."""
        from .operator import link_sample

        self.driver = driver
        self._link = (lambda: link_sample(driver)) if driver is not None else None
        self._sample = sample or engine.sample
        v = self.layout.view
        self._deck = (lambda: engine.deck_deflection(v.deck_x),
                      (lambda: engine.deck_deflection(v.surface_x)) if v.rough else None)
        self.status("running")
        self.on_step(engine, 0)

    def on_step(self, engine, k: int, row=None) -> None:
        """Copy this step into the ring (and every few steps a frame into the other); never waits."""
        r = self._row
        r[0] = engine.t
        r[1:-2] = self._sample() if row is None else row
        if self._link is not None:
            r[-2:] = self._link()
        self.rows.put(r)
        if k % self.every == 0:
            deck, surface = self._deck
            g, n = self._frame, len(r) - 2
            g[:n] = r[:-2]
            g[n:n + self._nd] = deck()
            if surface is not None:
                g[n + self._nd:] = surface()
            self.geo.put(g)

    def status(self, text: str) -> None:
        """The state of the test, shown as text in the view ("running", "ramping to safe: ...", "stopped: ...")."""
        if not self.closed:
            self.msgs.put_nowait(("status", text))

    def close(self, state=None, timeout=10.0) -> None:
        """Send the last rows and the final state, stop the live process (bounded wait) and free the rings."""
        if self.closed:
            return
        if state:
            self.status(state)
        self.closed = True
        self.msgs.put_nowait(("close",))
        end = time.monotonic() + timeout
        while self.proc.is_alive() and time.monotonic() < end:
            if self.back.poll(0.2):
                self._recv()
                break
        self._stop()

    def _stop(self) -> None:
        self.msgs.cancel_join_thread()
        if self.proc.is_alive():
            self.proc.join(2.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(2.0)
        for ring in (self.rows, self.geo):
            if ring.head is not None:
                ring.close()


def _port_free(port: int) -> bool:
    import socket

    with socket.socket() as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _live_main(layout, options, limits, rows_name, rows_width, rows_cap, geo_name, geo_width, geo_cap, msgs, back):
    """The live process: serve, then every ``series_ms`` send what the rings hold that is new."""
    import queue as queues
    import signal
    import traceback

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the test; the parent then closes us
    try:
        import rerun as rr

        from .blueprint import blueprint
        from .monitor import OperatorPanel
        from .writer import RrdWriter

        rows, geo = Ring(rows_width, rows_cap, rows_name), Ring(geo_width, geo_cap, geo_name)
        rec = RrdWriter.open_stream(layout)
        grpc = rec.serve_grpc(grpc_port=options.port, default_blueprint=blueprint(layout, live=True, limits=limits),
                              server_memory_limit="25%")
        rr.serve_web_viewer(web_port=options.web_port, open_browser=False, connect_to=grpc)
        writer = RrdWriter(None, layout, rec=rec)
        panel = OperatorPanel(layout, rec)
        panel.set_limits(limits)
        host = options.host
        from ..view import web_url

        back.send(("info", {"grpc": grpc.replace("127.0.0.1", host),
                            "url": web_url(options.web_port, options.port, host)}))
    except BaseException:
        try:
            back.send(("error", traceback.format_exc().strip().splitlines()[-1]))
        except OSError:
            pass
        return
    import numpy as np

    nch = len(layout.channel_names)
    nd, v = len(layout.view.deck_x), layout.view
    dt = layout.setup.dt
    keep = max(1, int(round(1.0 / (options.series_hz * dt))))
    import multiprocessing as mp

    parent = mp.parent_process()
    closing = False
    while True:
        if parent is not None and not parent.is_alive():  # the test's process died: stop serving
            break
        try:
            while True:
                msg = msgs.get_nowait()
                if msg[0] == "close":
                    closing = True
                elif msg[0] == "status":  # every change of state is shown, however brief
                    panel.state = msg[1]
                    panel.log_status(rows.dropped, geo.dropped, force=True)
        except queues.Empty:
            pass
        R, lost = rows.read()
        if len(R):
            sent = np.round(R[:, 0] / dt).astype(np.int64) % keep == 0  # every keep-th step of the run
            if sent.any():
                writer.log_block(R[sent, 0], R[sent, 1:1 + nch])
            panel.log_rows(R[:, 0], R[:, 1:1 + nch], R[:, -2:], sent, lost)
        G, _ = geo.read()
        if len(G):
            writer.log_geometry(G[:, 0], G[:, 1:1 + nch], G[:, 1 + nch:1 + nch + nd],
                                G[:, 1 + nch + nd:] if v.rough else None)
        panel.log_status(rows.dropped, geo.dropped, force=closing)
        if closing:
            break
        time.sleep(options.series_ms / 1e3)
    rec.flush()
    try:
        back.send(("done",))
    except OSError:
        pass
    time.sleep(0.5)  # let the server hand the last messages to connected viewers
    rec.disconnect()
    rows.close()
    geo.close()
