"""Rerun recordings of a crossing: every channel as a time series, the deformed bridge and
the moving vehicle at a lower rate, and a blueprint so the file opens ready to read.

Wiring into a run (``vbcs run ... --rerun FILE.rrd``)::

    rec = Recorder("results/case1/case1.rrd", setup, background=True)  # before the engine is built
    engine = make_engine("handcoded", setup)
    rec.start(engine)                                    # binds, logs the t = 0 row
    try:
        summary = simulate(engine, out, Provenance.of(scenario), on_step=rec.on_step)
    finally:
        rec.close()                                      # sends the rest, writes the footer

(``Recorder.for_engine(path, engine, ...)`` = construct + ``start`` for an existing engine;
``recording(path, setup, ...)`` = the context manager the commands use.)

``on_step`` only copies the row into a buffer (and, every ``1 / geometry_rate`` s, the
deck shape from ``engine.deck_deflection``); every ``flush_rows`` steps the buffer goes out
as columns. With ``background=True`` the rerun side (importing rerun, encoding, writing)
runs in a child process, so the run itself pays only for the buffering; scripts that use it
must guard their entry point with ``if __name__ == "__main__":`` (multiprocessing "spawn").

The modules: :mod:`.style` (colours, 1-2-5 scales), :mod:`.sideview` (geometry of the
drawing), :mod:`.layout` (which channel goes where), :mod:`.blueprint` (the views),
:mod:`.writer` (the rerun side), :mod:`.background` (the writer process), :mod:`.recorder`
(the front end). Entity paths: docs/recordings.md. Units SI; the XY monitors in mm (kN).
"""

_EXPORTS = {
    "GEOMETRY_RATE": "layout", "Layout": "layout", "Series": "layout", "actuator_channels": "layout",
    "actuator_names": "channels", "series_layout": "layout", "FLUSH_ROWS": "recorder", "Recorder": "recorder",
    "recording": "recorder", "SideView": "sideview", "default_exaggeration": "scales",
    "default_force_scale": "scales", "nice": "style", "nice_floor": "style", "RecordingError": ".errors",
    "RrdWriter": "writer", "LiveView": "live", "LiveOptions": "live",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name):
    """Lazy exports: ``vbcs_mb.record.live`` (the CLI's options) imports without numpy or rerun."""
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
