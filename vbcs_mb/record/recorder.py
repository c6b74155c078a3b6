"""The front end a run talks to: buffers rows and side-view frames, hands them to a writer in blocks.

The writer's modules (rerun's side, the drawing) are imported when a recorder is made, not with
this module: a run without ``--rerun`` or a live view does not pay for them (~50 ms)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .style import GEOMETRY_RATE

FLUSH_ROWS = 4096  # buffered steps per send_columns call


class Recorder:
    """Records one crossing to an .rrd file (see :mod:`vbcs_mb.record` for the wiring).

    ``path``: the .rrd file; ``setup``: the crossing (for a hybrid run the full setup, with
    the specimen car, so it is drawn); ``channel_names``: the row order (``engine.channel_names``
    plus, in a hybrid run, ``driver.names``; without ``t``; default: the channels of
    :func:`vbcs_mb.engines.base.channel_names`, so a background recorder can be started
    before the engine is built); ``geometry_rate``: side-view frames per simulated second;
    ``exaggeration``: vertical displacement factor of the side view (None:
    :func:`~vbcs_mb.record.scales.default_exaggeration`); ``specimen_car``: the carriage
    tested in the lab; ``actuators``: the site's ActuatorSpecs (drawn; their control mode picks
    the monitored quantity); ``flush_rows``: steps buffered per send; ``name``: the recording's
    name (default: the scenario file's stem); ``force_scale``: N per metre of contact-force
    arrow; ``background``: write from a child process.

    A writer that fails does not stop the run: the recorder drops everything after the error
    and :meth:`close` raises it as :class:`~vbcs_mb.errors.RecordingError` (one line).
    """

    def __init__(self, path, setup, channel_names=None, geometry_rate=GEOMETRY_RATE, exaggeration=None,
                 specimen_car=None, actuators=None, flush_rows=FLUSH_ROWS, name=None, force_scale=None,
                 background=False):
        if channel_names is None:
            from ..engines.base import channel_names as default_names

            channel_names = default_names(setup)
        from .background import ChildWriter
        from .layout import Layout
        from .writer import RrdWriter

        self.path = Path(path)
        self.layout = Layout(setup, channel_names, geometry_rate, exaggeration, specimen_car, actuators, name,
                             force_scale)
        L = self.layout
        self.channel_names, self.every, self.exaggeration = L.channel_names, L.every, L.exaggeration
        self.force_scale, self.geometry_rate, self.specimen_car = L.force_scale, L.geometry_rate, L.specimen_car
        self.writer = ChildWriter(path, L) if background else RrdWriter(path, L)
        self.error = None
        self._sample = None
        self._deck = None
        self._cap = max(1, int(flush_rows))
        self._t, self._rows, self._n = np.empty(self._cap), np.empty((self._cap, len(L.channel_names))), 0
        self._geo_t, self._geo_rows, self._geo_deck, self._geo_surface = [], [], [], []
        self.closed = False

    @classmethod
    def for_engine(cls, path, engine, driver=None, setup=None, **kw) -> "Recorder":
        """A recorder for ``engine`` (and the hybrid ``driver``), having logged the current state as
        the first row (the t = 0 row of timeseries.csv). ``setup`` defaults to ``engine.setup``; a
        hybrid run passes the full one. With a driver, ``actuators`` defaults to ``driver.acts``."""
        names = list(engine.channel_names) + (list(driver.names) if driver is not None else [])
        if driver is not None:
            kw.setdefault("actuators", getattr(driver, "acts", None))
        rec = cls(path, setup or engine.setup, names, **kw)
        rec.start(engine, driver)
        return rec

    @property
    def rows_logged(self) -> int:
        return self.writer.rows_logged

    @property
    def frames_logged(self) -> int:
        return self.writer.frames_logged

    # --- feeding it ------------------------------------------------------------------
    def start(self, engine, driver=None) -> None:
        """Bind to ``engine`` (and ``driver``) and log their current state as the first row and frame."""
        names = list(engine.channel_names) + (list(driver.names) if driver is not None else [])
        if names != self.channel_names:
            extra = sorted(set(names) ^ set(self.channel_names))[:3]
            raise ValueError(f"the recorder was made for other channels than the engine's{' and driver' * bool(driver)}"
                             f" ({len(self.channel_names)} vs {len(names)}; e.g. {extra or 'a different order'})")
        if driver is None:
            self._sample = engine.sample
        else:
            self._sample = lambda: np.concatenate([engine.sample(), driver.sample(engine)])
        self._bind_deck(engine)
        self.on_step(engine, 0)

    def _bind_deck(self, engine) -> None:
        v = self.layout.view
        self._deck = (lambda: engine.deck_deflection(v.deck_x),
                      (lambda: engine.deck_deflection(v.surface_x)) if v.rough else None)

    def on_step(self, engine, k: int, row=None) -> None:
        """``simulate(..., on_step=rec.on_step)``: buffer this step's row; every few steps a side-view frame."""
        if self.error is not None:
            return
        i = self._n
        if row is None:
            row = self._sample() if self._sample is not None else engine.sample()
        self._t[i] = engine.t
        self._rows[i] = row
        self._n = i + 1
        if k % self.every == 0:
            self._frame(engine, row)
        if self._n == self._cap:
            self.flush()

    def log_engine_state(self, engine) -> None:
        """Buffer one side-view frame of the engine's current state (sent with the next flush)."""
        if self._deck is None:
            self._bind_deck(engine)
        self._frame(engine, self._sample() if self._sample is not None else engine.sample())

    def _frame(self, engine, row) -> None:
        self._geo_t.append(engine.t)
        self._geo_rows.append(np.array(row))
        deck, surface = self._deck
        self._geo_deck.append(deck())
        if surface is not None:
            self._geo_surface.append(surface())

    def flush(self) -> None:
        """Send the buffered rows and frames (after a writer error: drop them)."""
        from ..errors import RecordingError

        try:
            if self._n and self.error is None:
                self.writer.log_block(self._t[: self._n], self._rows[: self._n])
            if self._geo_t and self.error is None:
                deck = np.array(self._geo_deck) if self._geo_deck else None
                surface = np.array(self._geo_surface) if self._geo_surface else None
                self.writer.log_geometry(np.array(self._geo_t), np.array(self._geo_rows), deck, surface)
        except RecordingError as e:
            self.error = e
        self._n = 0
        self._geo_t, self._geo_rows, self._geo_deck, self._geo_surface = [], [], [], []

    def log_block(self, t, rows) -> None:
        """Log n steps at once, now: t (n,) in s, rows (n, len(channel_names)) in channel order."""
        self.writer.log_block(t, rows)

    def log_geometry(self, t, rows, deck=None, surface=None) -> None:
        """Log side-view frames now: t (G,), rows (G, channels); ``deck`` (G, len(layout.view.deck_x)) and
        ``surface`` (G, len(layout.view.surface_x)): sampled deck deflections (m), else the deck is drawn
        piecewise linear through the midspan displacements."""
        self.writer.log_geometry(t, rows, deck, surface)

    def close(self) -> None:
        """Send what is buffered, write the footer and close the file (idempotent); raise a writer error."""
        if self.closed:
            return
        self.closed = True
        self.flush()
        from ..errors import RecordingError

        try:
            self.writer.close()
        except RecordingError as e:
            self.error = self.error or e
        if self.error is not None:
            raise self.error

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class recording:
    """``--rerun FILE.rrd`` and ``--rerun-live``: a background recorder and/or a live view, fed by simulate's
    on_step hook (nothing without either).

    ``with recording(path, setup, live=options, driver=driver, **options) as rec:
    simulate(..., on_step=rec.bind(engine, driver))``. Leaving the block closes both but does not raise a
    writer failure: the caller finishes its own work first (the hybrid test's safe ramp, the summary) and
    then calls :meth:`linger` (the live view stays up for late viewers) and :meth:`check`. :meth:`status` shows
    the state of the test in the live view.
    """

    def __init__(self, path, setup, live=None, driver=None, **kw):
        self.rec = Recorder(path, setup, background=True, **kw) if path else None
        self.error = None
        self.live = None
        self._state = None
        if live is not None:
            from .live import LiveView
            from .operator import limits

            layout = self.rec.layout if self.rec is not None else _layout(setup, **kw)
            try:
                self.live = LiveView(live, layout, limits(driver))
            except BaseException:
                if self.rec is not None:  # do not leave the file's writer process behind
                    from ..errors import RecordingError

                    try:
                        self.rec.close()
                    except RecordingError:
                        pass
                raise

    def bind(self, engine, driver=None):
        if self.rec is None and self.live is None:
            return None
        if driver is None:
            sample = engine.sample
        else:
            sample = lambda: np.concatenate([engine.sample(), driver.sample(engine)])  # noqa: E731
        if self.rec is not None:
            self.rec.start(engine, driver)
        if self.live is None:
            return self.rec.on_step
        self.live.start(engine, driver, sample)
        if self.rec is None:
            return self.live.on_step
        rec, live = self.rec, self.live

        def on_step(engine, k):
            row = sample()
            rec.on_step(engine, k, row)
            live.on_step(engine, k, row)

        return on_step

    def status(self, text: str) -> None:
        """The test's state for the live view: "running", "ramping to safe: why", "stopped: why", "complete"."""
        self._state = text
        if self.live is not None:
            self.live.status(text)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if self.live is not None:
            state = self._state or "complete"
            if exc_type is not None:  # an error: no time for late viewers
                self.live.close(f"stopped: {exc_type.__name__}: {exc}")
            else:  # everything sent; still served until linger() (late viewers)
                self.live.finish(state)
        if self.rec is not None:
            from ..errors import RecordingError

            try:
                self.rec.close()
            except RecordingError as e:
                self.error = e

    def linger(self, log=None) -> None:
        """After the results are written: keep the live view up for viewers that join late
        (:meth:`~vbcs_mb.record.live.LiveView.linger`), then close it. Nothing without a live view."""
        if self.live is not None:
            self.live.linger(log or (lambda line: print(line, flush=True)))

    def check(self) -> None:
        """Raise the writer's failure, if there was one (a VbcsError: the CLI prints one line, exit 2)."""
        if self.error is not None:
            raise self.error


def _layout(setup, channel_names=None, geometry_rate=GEOMETRY_RATE, exaggeration=None, specimen_car=None,
            actuators=None, name=None, force_scale=None, **_):
    from .layout import Layout

    if channel_names is None:
        from ..engines.base import channel_names as default_names

        channel_names = default_names(setup)
    return Layout(setup, channel_names, geometry_rate, exaggeration, specimen_car, actuators, name, force_scale)
