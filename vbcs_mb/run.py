"""The run loop: step an engine, guard and keep the rows, summarise; files only when asked.

For example (a sketch, not a doctest)::

    setup = load("scenarios/case1.toml").to_setup()
    result = simulate(make_engine("handcoded", setup))           # in memory
    result = simulate(make_engine("handcoded", setup), "results/case1")   # and on disk

Every run ends with a ``status``: ``complete`` (reached t_end), ``interrupted`` (a signal,
or the hybrid loop's interlocks: ``reason`` says which), ``diverged`` (the divergence
guard, :mod:`vbcs_mb.guard`, or the engine found a non-physical state) or ``failed``
(the engine could not take a step). Whatever ended it, the rows computed up to the last
good step are kept (in the Result and, with ``out``, in ``timeseries.csv``) and the
summary is written; ``diverged`` and ``failed`` then raise (:class:`DivergedError`,
:class:`RunFailed`) with the Result attached, so the CLI prints one line and exits 2.
"""

from __future__ import annotations

import inspect
import os
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np

from .errors import DivergedError, OutputError, RunFailed, VbcsError
from .guard import Guard, roughness_bound, static_scale
from .output import TimeseriesWriter, write_summary
from .pacing import Pacer, Signals, StopRun
from .provenance import Provenance
from .result import Result


def simulate(engine, out=None, provenance: Provenance | None = None, block=500, on_step=None, driver=None,
             realtime=False, summary_setup=None, signals=None, analyse=True, extra_summary=None,
             summary_file=True) -> Result:
    """Run ``engine`` to ``setup.t_end``; return the :class:`Result`; with ``out`` also write
    ``timeseries.csv`` (in blocks, as it goes) and ``summary.json`` there.

    ``provenance``: where the run comes from, for its summary (``Provenance.of(scenario)``: the
    scenario's file, digest and roughness seed; the package versions); by default the setup's
    source, with no digest or seed.

    Without a driver, ``on_step`` or ``realtime``, an engine with ``advance`` is advanced a block
    at a time (its rows and checks are those of step-by-step stepping: tests/test_stepping.py).

    ``on_step(engine, k)`` is called after every step (recordings); a hook with a ``row`` parameter is
    called ``on_step(engine, k, row=...)`` with the step's row as just recorded (the channels without
    ``t``; a view of the run's rows: copy what you keep), so it need not sample it again. A ``driver`` (the hybrid
    loop) adds channels ``driver.names``: ``driver.before_step(engine, k)`` runs before step k
    (exchange with the lab; it may raise :class:`StopRun`) and ``driver.sample(engine)``
    returns its channel values. ``realtime`` paces the loop to the wall clock (a row per
    step). ``signals``: a :class:`Signals` installed by the caller (the hybrid test keeps it
    through its safe ramp); by default one is installed for the run. ``analyse=False`` leaves the
    engineering outputs out of the summary (a verification's runs: :mod:`vbcs_mb.verified`);
    ``extra_summary``: fields added to the summary (before it is written); ``summary_file=False``
    streams ``timeseries.csv`` into ``out`` but leaves ``summary.json`` to the caller (a verified run's
    first run: its rows are on disk as they come, the folder does not look complete).
    """
    setup = engine.setup
    extra = list(driver.names) if driver is not None else []
    names = ["t"] + list(engine.channel_names) + extra
    n = setup.n_steps
    data = np.empty((n + 1, len(names)))
    ne = len(engine.channel_names) + 1
    guard = Guard(names[1:], setup.bridge, roughness_bound(setup), static_scale(setup))

    def record(k):
        data[k, 0], data[k, 1:ne] = engine.t, engine.sample()
        if driver is not None:
            data[k, ne:] = driver.sample(engine)

    pacer = Pacer(setup.dt, n) if realtime else None
    if realtime:
        block = 1  # a row per step: no block write stalls the paced loop (~50 us a row)
    status, reason, last, good, written = "complete", None, 0, -1, 0
    wall, start = 0.0, time.perf_counter()
    record(0)
    good, status, reason = _checked(guard, data, -1, 0, engine)  # a start that is not physical: no step
    blocks = driver is None and on_step is None and not realtime and hasattr(engine, "advance")
    # a block's text formatted beside the next block's steps (both compiled, without the GIL), where it can be
    behind = blocks and out is not None and (os.cpu_count() or 1) > 1 and not _python_mode()
    writer = TimeseriesWriter(Path(out) / "timeseries.csv", names, behind=behind) if out is not None else None
    takes_row = on_step is not None and _takes_row(on_step)

    def checkpoint() -> bool:
        """Check the rows since the last check (the guard); write those that passed. False: stop."""
        nonlocal good, status, reason, written
        good, status, reason = _checked(guard, data, good, last, engine)
        if status != "complete":
            return False
        if writer is not None:
            try:
                writer.write(data[written:good + 1])
            except OutputError as e:  # a full disk: stop here, every row so far is in the file (and in memory)
                status, reason = "failed", f"{e}: the run stopped at t = {data[good, 0]:.4f} s"
                return False
        written = good + 1
        return True

    try:
        # overflow and NaN are the guard's to report (one line), not numpy warnings on every step
        with (nullcontext(signals) if signals is not None else Signals()) as sig, (pacer or nullcontext()), \
                np.errstate(over="ignore", invalid="ignore"):
            while blocks and last < n and status == "complete":  # the fast path: a block of steps per call
                # (same rows, same checks)
                if last - good >= block and not checkpoint():
                    break
                m = min(block - (last - good), n - last)
                t0 = time.perf_counter()
                try:
                    engine.advance(m, data[last + 1:last + 1 + m])
                except VbcsError as e:
                    last += getattr(e, "steps", 0)
                    status, reason = ("diverged" if isinstance(e, DivergedError) else "failed"), str(e)
                    break
                last += m
                wall += time.perf_counter() - t0
                if sig.count:
                    status, reason = "interrupted", sig.first
                    break
            for k in range(1, n + 1) if not blocks and status == "complete" else ():
                if last - good >= block and not checkpoint():
                    break
                t0 = pacer.wait(k) if pacer else time.perf_counter()
                try:
                    if driver is not None:
                        driver.before_step(engine, k)
                    engine.step()
                except StopRun as e:
                    status, reason = "interrupted", str(e)
                    break
                except DivergedError as e:
                    status, reason = "diverged", str(e)
                    break
                except VbcsError as e:
                    status, reason = "failed", str(e)
                    break
                record(k)
                last = k
                if pacer:
                    pacer.done(k, t0)
                wall += time.perf_counter() - t0
                if on_step is not None:
                    if takes_row:
                        on_step(engine, k, row=data[k, 1:])
                    else:
                        on_step(engine, k)
                if sig.count:
                    status, reason = "interrupted", sig.first
                    break
            checked, status2, reason2 = _checked(guard, data, good, last, engine)
            good = checked
            if status in ("complete", "interrupted") and status2 != "complete":
                status, reason = status2, reason2
    finally:
        if writer is not None:
            try:
                if not writer.failed:
                    writer.write(data[written:good + 1])
                    writer.wait()
            except OutputError as e:
                lost = f"{e}: the run's last rows (to t = {data[good, 0]:.4f} s) are not in it"
                if status == "complete":
                    status, reason = "failed", lost
                else:  # stopped for its own reason: that stays the reason, this is added
                    reason = f"{reason}; {lost}" if reason else lost
            finally:
                writer.close()
    rows = data[: good + 1]
    steps = max(good, 0)  # good = -1: the start itself was not physical (no row is kept)
    t_last = float(rows[-1, 0]) if len(rows) else 0.0
    prov = provenance if provenance is not None else Provenance(str(setup.source))
    summary = {
        "status": status,
        "reason": reason,
        "scenario": prov.source,
        "scenario_sha256": prov.scenario_sha256,
        "seed": prov.seed,
        **_describe(engine),
        "dt": setup.dt,
        "steps": steps,
        "t_end": t_last,
        "motion": setup.law.describe(t_last),  # the speed range (km/h) of the crossing that was run
        "timing": {"wall_time": wall, "wall_time_total": time.perf_counter() - start,
                   "us_per_step": wall / max(steps, 1) * 1e6,
                   "real_time_factor": t_last / wall if wall > 0 and t_last > 0 else None},
        "versions": dict(prov.versions),
    }
    if pacer:  # paced: the pacing says how fast it went; compute time alone is no real-time factor
        summary["timing"] = {"wall_time_total": summary["timing"]["wall_time_total"], "realtime": pacer.report(steps)}
    # one transposed copy, each channel a contiguous row of it (231 strided column copies of Case 2's rows
    # at a quarter step took ~60 ms of a verified run; the values are the same)
    channels = dict(zip(names, by_channel(rows)))
    for line in getattr(engine, "station_warnings", ()):  # output.stations on a mesh too coarse (measured)
        from .wheels import add_warning

        add_warning(summary, line)
    if status in ("complete", "interrupted") and steps >= 2 and analyse:
        from .analysis import summarize
        from .wheels import add_warning

        flights = engine.flights() if hasattr(engine, "flights") else None
        if driver is not None and hasattr(driver, "flights"):  # the specimen's wheels, in the lab
            flights = {**(flights or {}), **driver.flights()}
        fields = summarize(summary_setup or setup, channels, flights)
        for line in fields.pop("warnings", ()):
            add_warning(summary, line)
        summary.update(fields)
    elif status in ("diverged", "failed"):
        summary["undefined"] = {"engineering outputs": f"the run {status}"}
    summary.update(extra_summary or {})
    result = Result(channels, summary, Path(out) if out is not None else None)
    if out is not None and summary_file:
        try:
            write_summary(Path(out) / "summary.json", summary)
        except OutputError as e:  # the rows are in memory (the Result); say what is on disk
            rows_on_disk = writer.rows if writer is not None else 0
            raise RunFailed(f"{reason + '; ' if reason else ''}{e}: {out} holds {rows_on_disk} rows of "
                            f"timeseries.csv and no summary", result) from None
    if status == "diverged":
        err = DivergedError(reason)
        err.result = result
        raise err
    if status == "failed":
        raise RunFailed(reason, result)
    return result


def by_channel(rows: np.ndarray, block: int = 256) -> np.ndarray:
    """``rows.T`` as a C-contiguous copy (each channel a contiguous row), transposed ``block`` rows at a time:
    the same values as ``np.ascontiguousarray(rows.T)``, whose copy strides through all of ``rows`` for every
    output row (Case 2's 5790 x 231: ~14 ms; in blocks of 256 rows, each in the cache while it is read: ~2 ms).

    >>> by_channel(np.arange(6.0).reshape(3, 2), block=2).tolist()
    [[0.0, 2.0, 4.0], [1.0, 3.0, 5.0]]
    """
    out = np.empty((rows.shape[1], rows.shape[0]), dtype=rows.dtype)
    for a in range(0, rows.shape[0], block):
        out[:, a:a + block] = rows[a:a + block].T
    return out


def _python_mode() -> bool:
    """Whether the kernels run as plain Python (a first run): then the text holds the GIL, nothing to overlap."""
    from .engines.jit import python_mode

    return python_mode()


def _takes_row(hook) -> bool:
    """Whether ``hook`` has a parameter named ``row`` (then simulate hands it the step's row)."""
    try:
        return "row" in inspect.signature(hook).parameters
    except (TypeError, ValueError):
        return False


def _describe(engine) -> dict:
    d = engine.describe() if hasattr(engine, "describe") else {"engine": engine.name}
    return {"engine": d.get("engine", engine.name), "integrator": d.get("integrator")}


def _checked(guard, data, good, last, engine):
    """Guard rows good+1..last: (last good row, status, reason)."""
    if last <= good:
        return good, "complete", None
    v = guard.first_violation(data[good + 1:last + 1, 1:])
    if v is None:
        return last, "complete", None
    i, channel, value = v
    bad = good + 1 + i
    cause = engine.diagnose() if hasattr(engine, "diagnose") else ""
    return bad - 1, "diverged", guard.message(data[bad, 0], channel, value) + (f"; likely cause: {cause}" if cause
                                                                               else "")
