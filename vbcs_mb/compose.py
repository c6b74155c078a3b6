"""The compositions behind :mod:`vbcs_mb.api`: a run and a hybrid test of a loaded scenario.

Each stage is a module of its own (the scenario's Setup, the resource estimate, the engine, the
run loop, the recording, the result folder); these functions put them together the one way every
caller uses: the API (:func:`vbcs_mb.api.run`, :func:`~vbcs_mb.api.hybrid`,
:func:`~vbcs_mb.api.crosscheck`) and a sweep's worker (:func:`vbcs_mb.sweep.worker.run_point`),
so a sweep's run is a ``vbcs run``. They take a loaded :class:`~vbcs_mb.scenario.loader.Scenario`
(the API pins the threads and loads paths) and return ``(result, recording)``: the caller raises a
failed recording (``recording.check()``) once the results are written.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path

from .output import ResultFolder
from .provenance import Provenance


@contextmanager
def folder(out, kind: str = "run", log=None):
    """The scratch folder to write into (moved to ``out`` when the summary is there), or None. ``out`` is
    checked at once (:class:`~vbcs_mb.resultfolder.ResultFolder`: never a folder vbcs did not write,
    never one another vbcs is writing); ``log`` hears when an earlier result was replaced."""
    if out is None:
        yield None
        return
    with ResultFolder(out, kind, notice=log) as tmp:
        yield tmp


def announce(rec, log) -> None:
    """The live view's address, before the run starts (``log``, else stdout)."""
    if rec.live is not None:
        (log or (lambda line: print(line, flush=True)))(f"live view: open {rec.live.url}")


def end_state(result) -> str:
    """The run's final state for the live view."""
    return "complete" if result.status == "complete" else f"stopped: {result.summary.get('reason')}"


def done(result, out, tmp):
    """Point the result at its final folder (and its parts at theirs)."""
    if out is not None:
        result.path = Path(out)
        for part in result.parts.values():
            if getattr(part, "path", None) is not None:
                part.path = Path(out) / Path(part.path).relative_to(tmp)
    return result


def run_scenario(sc, engine: str = "handcoded", out=None, rerun=None, realtime: bool = False, allow_large: bool = False,
                 log=None, live=None, name=None):
    """:func:`vbcs_mb.api.run` of a loaded scenario ``sc``: (the :class:`~vbcs_mb.result.Result`, its recording).
    An ``out`` that must not be written is refused before anything is built."""
    from .engines import make_engine
    from .engines.jit import compiled_only
    from .estimate import check_resources
    from .record import recording
    from .run import simulate
    from .verified import run as verified_run

    named = {"name": name} if name else {}
    with folder(out, "run", log) as tmp:
        _prefetch(sc, engine, out)
        setup = sc.to_setup()
        check_resources(setup, engine, out=tmp, allow_large=allow_large or sc["run.allow_large"], log=log)
        with recording(rerun, setup, live=live, **named) as rec:  # its processes start first
            announce(rec, log)
            if setup.verify != "off" and not realtime:  # measured: the run at halved steps (vbcs_mb.verified)
                recorded = bool(rerun) or live is not None  # (recording's own test) else no repeat of the reported run
                result = verified_run(setup, engine, Provenance.of(sc), on_first=rec.bind if recorded else None,
                                      stream=tmp, allow_large=allow_large or sc["run.allow_large"])
                if tmp is not None:
                    result.write_into(tmp)
            else:
                with compiled_only(realtime):  # a cold cache: a paced run compiles first rather than step in Python
                    eng = make_engine(engine, setup)
                try:
                    result = simulate(eng, tmp, Provenance.of(sc), on_step=rec.bind(eng), realtime=realtime,
                                      extra_summary=_unverified(setup))
                finally:
                    eng.close()
            rec.status(end_state(result))
    return done(result, out, tmp), rec


def _prefetch(sc, engine: str, out) -> None:
    """The cached kernels this run will call, loaded beside its build (:func:`~vbcs_mb.engines.loading.prefetch`):
    the hand-coded engine's time loop, ``timeseries.csv``'s formatter, the summary's static crawl and filter."""
    from .engines import jit
    from .engines.coupling import influence_sum
    from .engines.loading import prefetch
    from .filters import sosfilt

    if jit.python_mode() or os.environ.get("VBCS_KERNELS") == "python":  # the kernels as plain Python: none loaded
        return
    kernels = []
    if engine == "handcoded":
        from .engines.handcoded import COMPILED
        from .engines.stepping import ADVANCE

        method = COMPILED.get(sc["handcoded.integrator"])
        kernels += [ADVANCE[method]] if method is not None else []
    if out is not None:
        from .csvtext import _format

        kernels.append(_format)
    prefetch(kernels + [influence_sum, sosfilt])


def _unverified(setup) -> dict:
    why = "run.verify = \"off\"" if setup.verify == "off" else "a paced (real-time) run"
    return {"verification": {"mode": setup.verify, "status": "skipped", "reason": why}}


def hybrid_scenario(sc, engine: str = "handcoded", site=None, compensation=None, realtime: bool = False,
                    reference: bool = True, out=None, rerun=None, key_file=None, site_options=None,
                    allow_large: bool = False, log=None, live=None):
    """:func:`vbcs_mb.api.hybrid` of a loaded scenario ``sc``: (the :class:`~vbcs_mb.result.Result`, its
    recording). A test that stops early raises :class:`~vbcs_mb.errors.HybridStopped`
    (its result pointed at ``out``)."""
    from .engines.jit import compiled_only
    from .hybrid.experiment import HybridStopped, assemble, run_test
    from .record import recording

    started = False
    try:
        with folder(out, "hybrid", log) as tmp:
            with compiled_only(realtime):  # a cold cache: a paced test compiles first rather than step in Python
                exp = assemble(sc, engine, site, compensation, site_options, realtime, key_file, reference=reference,
                               out=tmp, allow_large=allow_large, log=log)
            started, stopped = False, None
            try:
                names = list(exp.engine.channel_names) + list(exp.driver.names)
                with recording(rerun, exp.setup, live=live, driver=exp.driver, channel_names=names,
                               specimen_car=exp.exp_setup.car, actuators=exp.driver.acts) as rec:
                    announce(rec, log)
                    started = True
                    try:
                        result = run_test(exp, tmp, realtime, reference, on_step=rec.bind(exp.engine, exp.driver),
                                          status=rec.status)
                    except HybridStopped as e:  # shown as stopped after the safe ramp, raised once it is closed
                        stopped = e
                if stopped is not None:
                    raise stopped
            finally:
                if not started:  # the recording or the live view could not start: run_test never closed the site
                    exp.site.close()
                exp.engine.close()
    except HybridStopped as e:  # everything up to the stop is in `out` now (the message names it)
        done(e.result, out, tmp)
        if started:
            rec.linger(log)  # the live view shows the stop to viewers that join late
        raise
    return done(result, out, tmp), rec
