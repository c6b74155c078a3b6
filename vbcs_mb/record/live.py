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

Viewers may join at any moment: the live process keeps what it sent and serves it as one compact
.rrd (:mod:`.history`), which the printed address loads beside the live stream. After the test the
view stays up (:meth:`LiveView.linger`: until Enter or Ctrl-C on a terminal, else ``HOLD`` s, or
``--rerun-live-hold``), its status saying how the test ended; the ports can be reused at once.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from .ring import Ring

__all__ = ["LiveOptions", "LiveView", "Ring"]

DEFAULT_ADDRESS = "127.0.0.1:9876"
DEFAULT_WEB_PORT = 9090


@dataclass(frozen=True)
class LiveOptions:
    """Where to serve (``host`` only names the printed address: the servers listen on every interface),
    the web viewer's port (the history is served on the next one), how often the child sends (ms: each
    send is one message per entity, and a web viewer rendering in software ingests a few a second), at
    what rate (Hz: every step down to this), side-view frames (Hz), the ring's length (s); ``hold``: s the
    view stays up after the test (None: until Enter or Ctrl-C on a terminal, else :data:`HOLD`);
    ``server_buffer``: what rerun's gRPC server keeps for a viewer that connects (the history comes from
    :mod:`.history`: this only has to bridge the moment of joining)."""

    host: str = "127.0.0.1"
    port: int = 9876
    web_port: int = DEFAULT_WEB_PORT
    series_ms: float = 500.0
    series_hz: float = 200.0
    geometry_hz: float = 25.0
    ring_seconds: float = 8.0
    hold: float | None = None
    server_buffer: str = "256KiB"

    @property
    def history_port(self) -> int:
        return self.web_port + 1

    def url(self, host=None) -> str:
        """The web viewer's address: the history, then the live stream (one recording in the viewer)."""
        from ..view import web_url

        return web_url(self.web_port, self.port, host or self.host, history_port=self.history_port)


class LiveView:
    """The parent's side: starts the live process, then ``on_step`` feeds the rings (see the module doc).

    ``layout`` is the file recording's :class:`~vbcs_mb.record.layout.Layout` (same entities and
    blueprint, plus the operator's views); ``limits`` from :func:`vbcs_mb.record.operator.limits`.
    Raises :class:`~vbcs_mb.errors.RecordingError` if the viewer cannot be served.
    """

    def __init__(self, options: LiveOptions, layout, limits=None, timeout=120.0):
        import multiprocessing as mp

        import numpy as np

        from ..errors import RecordingError

        self.options, self.layout = options, layout
        for what, port in (("gRPC", options.port), ("web viewer", options.web_port),
                           ("history", options.history_port)):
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
        self.closed = self.finished = False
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
        if not self.finished:
            self.msgs.put_nowait(("status", text))

    def finish(self, state=None, timeout=10.0) -> None:
        """The test is over: send the last rows and its final state, and keep serving (bounded wait)."""
        if self.finished:
            return
        if state:
            self.status(state)
        self.finished = True
        self.msgs.put_nowait(("finish",))
        end = time.monotonic() + timeout
        while self.proc.is_alive() and time.monotonic() < end:
            if self.back.poll(0.2):
                self._recv()
                break

    def linger(self, log=print, hold=None, stdin=None) -> None:
        """Keep serving after the test for viewers that join late (:func:`.hold.wait_for_close`), then close."""
        from .hold import wait_for_close

        self.finish()
        if self.proc.is_alive():
            wait_for_close(self.url, self.options.hold if hold is None else hold, log, stdin, self.proc.is_alive)
        self.close()

    def close(self, state=None, timeout=10.0) -> None:
        """Finish (if not yet), stop the live process (bounded wait) and free the rings."""
        if self.closed:
            return
        self.finish(state, timeout)
        self.closed = True
        self.msgs.put_nowait(("close",))
        end = time.monotonic() + timeout
        while self.proc.is_alive() and time.monotonic() < end:
            if self.back.poll(0.2) and self._recv()[0] != "finished":
                break
        self._stop()

    def _stop(self) -> None:
        self.finished = self.closed = True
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
    """Whether a server can listen on ``port`` now: bound with SO_REUSEADDR, as rerun's and ours are, so a
    port whose last connections are in TIME_WAIT (a live view just closed) counts as free."""
    import socket

    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def _yield_to_the_loop(niceness: int = 10) -> None:
    """This process (the viewer's, or a file writer's) below the loop: nice +10, so on a busy machine the
    test's process (and, without SCHED_FIFO, its loop) gets the CPU first; this one falls behind instead
    (the ring then drops the oldest rows, counted)."""
    import os

    try:
        os.nice(niceness)
    except (AttributeError, OSError):
        pass


def _live_main(layout, options, limits, rows_name, rows_width, rows_cap, geo_name, geo_width, geo_cap, msgs, back):
    """The live process: serve, then every ``series_ms`` send what the rings hold that is new; after "finish"
    keep serving (the history too) until "close" or the test's process is gone."""
    import queue as queues
    import signal
    import traceback
    import uuid

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the test; the parent then closes us
    _yield_to_the_loop()
    try:
        import rerun as rr

        from ..filters import CausalLowpass
        from . import history as hist
        from .blueprint import blueprint
        from .channels import ACC30
        from .monitor import OperatorPanel
        from .writer import RrdWriter

        rows, geo = Ring(rows_width, rows_cap, rows_name), Ring(geo_width, geo_cap, geo_name)
        rid = str(uuid.uuid4())
        history = hist.History(layout, limits, rid)
        http = hist.serve(history, options.history_port)
        rec = RrdWriter.open_stream(layout, rid)
        grpc = rec.serve_grpc(grpc_port=options.port, default_blueprint=blueprint(layout, live=True, limits=limits),
                              server_memory_limit=options.server_buffer)
        rr.serve_web_viewer(web_port=options.web_port, open_browser=False, connect_to=grpc)
        writer = RrdWriter(None, layout, rec=rec, live=True)
        acc30 = CausalLowpass(layout.acc.cols if layout.acc is not None else [], layout.setup.dt)
        panel = OperatorPanel(layout, rec, history)
        panel.set_limits(limits)
        back.send(("info", {"grpc": grpc.replace("127.0.0.1", options.host), "url": options.url()}))
    except BaseException:
        try:
            back.send(("error", traceback.format_exc().strip().splitlines()[-1]))
        except OSError:
            pass
        return
    import multiprocessing as mp

    import numpy as np

    nch = len(layout.channel_names)
    nd, v = len(layout.view.deck_x), layout.view
    dt = layout.setup.dt
    keep = max(1, int(round(1.0 / (options.series_hz * dt))))
    parent = mp.parent_process()
    finishing, state = False, "running"  # -> "finished" (all sent, still serving) -> "close"

    def answer(msg):
        try:
            back.send(msg)
        except OSError:
            pass

    while True:
        if parent is not None and not parent.is_alive():  # the test's process died: stop serving
            break
        try:
            while True:
                msg = msgs.get_nowait()
                if msg[0] == "close":
                    state = "close"
                elif msg[0] == "finish":
                    finishing = True
                elif msg[0] == "status":  # every change of state is shown, however brief
                    panel.state = msg[1]
                    panel.log_status(rows.dropped, geo.dropped, force=True)
        except queues.Empty:
            pass
        if state == "close":
            break
        if state == "finished":
            time.sleep(0.2)
            continue
        R, lost = rows.read()
        if len(R):
            sent = np.round(R[:, 0] / dt).astype(np.int64) % keep == 0  # every keep-th step of the run
            if finishing and not sent[-1]:
                sent[-1] = True  # the last row of the test
            F = acc30(R[:, 1:1 + nch])
            if sent.any():
                writer.log_block(R[sent, 0], R[sent, 1:1 + nch])
                history.block(R[sent, 0], R[sent, 1:1 + nch])
                if F is not None:
                    writer.log_acc30(R[sent, 0], F[sent])
                    history.scalars(ACC30, R[sent, 0], F[sent])
            panel.log_rows(R[:, 0], R[:, 1:1 + nch], R[:, -2:], sent, lost)
        G, _ = geo.read()
        if len(G):
            parts = (G[:, 0], G[:, 1:1 + nch], G[:, 1 + nch:1 + nch + nd], G[:, 1 + nch + nd:] if v.rough else None)
            writer.log_geometry(*parts)
            history.geometry(*parts)
        panel.log_status(rows.dropped, geo.dropped, force=finishing)
        history.tick()
        if finishing:
            writer.log_ideal()
            writer.send_blueprint(limits)  # the value axes fixed around the whole test
            rec.flush()
            history.done = True
            state = "finished"
            answer(("finished",))
            continue
        time.sleep(options.series_ms / 1e3)
    rec.flush()
    answer(("done",))
    time.sleep(0.5)  # let the server hand the last messages to connected viewers
    http.shutdown()
    rec.disconnect()
    rows.close()
    geo.close()
