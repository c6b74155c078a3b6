"""The run loop: step an engine, guard and keep the rows, summarise; files only when asked.

>>> # doctest: +SKIP
>>> setup = load("scenarios/case1.toml").to_setup()
>>> result = simulate(make_engine("handcoded", setup))           # in memory
>>> result = simulate(make_engine("handcoded", setup), "results/case1")   # and on disk

Every run ends with a ``status``: ``complete`` (reached t_end), ``interrupted`` (a signal,
or the hybrid loop's interlocks: ``reason`` says which), ``diverged`` (the divergence
guard, :mod:`vbcs_mb.guard`, or the engine found a non-physical state) or ``failed``
(the engine could not take a step). Whatever ended it, the rows computed up to the last
good step are kept (in the Result and, with ``out``, in ``timeseries.csv``) and the
summary is written; ``diverged`` and ``failed`` then raise (:class:`DivergedError`,
:class:`RunFailed`) with the Result attached, so the CLI prints one line and exits 2.
"""

from __future__ import annotations

import gc
import os
import platform
import signal
import threading
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np

from . import __version__
from .errors import DivergedError, RunFailed, VbcsError
from .guard import Guard
from .output import TimeseriesWriter, write_summary
from .result import Result


class StopRun(Exception):
    """Raised by a driver to stop the run safely (an interlock); its message is recorded."""


class Signals:
    """Counts SIGINT / SIGTERM while installed, so loops can stop cleanly (and a safe ramp can
    tell a second Ctrl-C from a third). Only the main thread can take signals; elsewhere (a
    Dask worker thread) the count stays 0 and such runs are stopped by cancelling them."""

    def __init__(self):
        self.names, self._old = [], {}

    @property
    def count(self) -> int:
        return len(self.names)

    @property
    def first(self):
        return self.names[0] if self.names else None

    def _handler(self, signum, frame):
        self.names.append(signal.Signals(signum).name)

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old = {}
        return False


def versions() -> dict:
    """Versions of the packages a result depends on (read from metadata: nothing is imported)."""
    from importlib.metadata import PackageNotFoundError, version

    out = {"vbcs_mb": __version__, "python": platform.python_version()}
    for pkg in ("numpy", "scipy", "numba", "exudyn"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = None
    return out


class Pacer:
    """Paces a loop to the wall clock at dt; records each step's latency and the overruns.

    Step k (from 1) is due at t0 + (k - 1) dt and overruns if it ends after t0 + k dt.
    It sleeps until 0.4 ms before a step is due and spins the rest (sleep wakes late by
    tens of microseconds, more on a loaded machine); the loop runs with the garbage
    collector paused and, where the OS allows it, under SCHED_FIFO.
    """

    spin = 4e-4

    def __init__(self, dt: float, n: int):
        self.dt, self.latency, self.overruns = dt, np.zeros(n), 0
        self.t0 = None
        self.scheduler = "default"

    def __enter__(self):
        gc.disable()
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            self.scheduler = "SCHED_FIFO"
        except (AttributeError, OSError):
            pass
        return self

    def __exit__(self, *exc):
        if self.scheduler == "SCHED_FIFO":
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        gc.enable()

    def wait(self, k: int) -> float:
        """Wait until step k is due; return the start time of its work."""
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = now - (k - 1) * self.dt
        due = self.t0 + (k - 1) * self.dt
        if due - now > self.spin:
            time.sleep(due - now - self.spin)
        while now < due:
            now = time.perf_counter()
        return now

    def done(self, k: int, started: float) -> None:
        end = time.perf_counter()
        self.latency[k - 1] = end - started
        if end > self.t0 + k * self.dt:
            self.overruns += 1

    def report(self, steps: int) -> dict:
        lat = self.latency[:steps] * 1e6 if steps else np.zeros(1)
        return {"dt": self.dt, "steps": steps, "overruns": self.overruns, "scheduler": self.scheduler,
                "latency_p50_us": float(np.percentile(lat, 50)), "latency_p99_us": float(np.percentile(lat, 99)),
                "latency_max_us": float(lat.max())}


def roughness_bound(setup) -> float:
    """A bound on |r| (m) over the run: the profile's own, or sampled every 5 cm (at most 10^5
    points) if it has none; non-finite values are left to the guard's finiteness check."""
    prof = setup.profile
    if hasattr(prof, "bound"):
        b = float(prof.bound())
    else:
        lo, hi = -setup.vehicle.length - 1.0, setup.speed * setup.t_end + 1.0
        x = np.linspace(lo, hi, int(min(1e5, max(2.0, (hi - lo) / 0.05))))
        with np.errstate(invalid="ignore"):
            b = float(np.nanmax(np.abs(np.asarray(prof(x), dtype=float)), initial=0.0))
    return b if np.isfinite(b) else 0.0


def simulate(engine, out=None, scenario=None, block=500, on_step=None, driver=None, realtime=False,
             summary_setup=None, signals=None) -> Result:
    """Run ``engine`` to ``setup.t_end``; return the :class:`Result`; with ``out`` also write
    ``timeseries.csv`` (in blocks, as it goes) and ``summary.json`` there.

    Without a driver, ``on_step`` or ``realtime``, an engine with ``advance`` is advanced a block
    at a time (its rows and checks are those of step-by-step stepping: tests/test_stepping.py).

    ``on_step(engine, k)`` is called after every step (recordings). A ``driver`` (the hybrid
    loop) adds channels ``driver.names``: ``driver.before_step(engine, k)`` runs before step k
    (exchange with the lab; it may raise :class:`StopRun`) and ``driver.sample(engine)``
    returns its channel values. ``realtime`` paces the loop to the wall clock (a row per
    step). ``signals``: a :class:`Signals` installed by the caller (the hybrid test keeps it
    through its safe ramp); by default one is installed for the run.
    """
    setup = engine.setup
    extra = list(driver.names) if driver is not None else []
    names = ["t"] + list(engine.channel_names) + extra
    n = setup.n_steps
    data = np.empty((n + 1, len(names)))
    ne = len(engine.channel_names) + 1
    guard = Guard(names[1:], setup.bridge, roughness_bound(setup))
    writer = TimeseriesWriter(Path(out) / "timeseries.csv", names) if out is not None else None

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

    def checkpoint() -> bool:
        """Check the rows since the last check (the guard); write those that passed. False: stop."""
        nonlocal good, status, reason, written
        good, status, reason = _checked(guard, data, good, last, engine)
        if status != "complete":
            return False
        if writer is not None:
            writer.write(data[written:good + 1])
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
            writer.write(data[written:good + 1])
            writer.close()
    rows = data[: good + 1]
    steps = max(good, 0)  # good = -1: the start itself was not physical (no row is kept)
    t_last = float(rows[-1, 0]) if len(rows) else 0.0
    summary = {
        "status": status,
        "reason": reason,
        "scenario": str(setup.source),
        "scenario_sha256": scenario.digest() if scenario is not None else None,
        "seed": scenario["roughness.seed"] if scenario is not None else None,
        **_describe(engine),
        "dt": setup.dt,
        "steps": steps,
        "t_end": t_last,
        "timing": {"wall_time": wall, "wall_time_total": time.perf_counter() - start,
                   "us_per_step": wall / max(steps, 1) * 1e6,
                   "real_time_factor": t_last / wall if wall > 0 and t_last > 0 else None},
        "versions": versions(),
    }
    if pacer:
        summary["timing"]["realtime"] = pacer.report(steps)
    channels = {name: rows[:, i].copy() for i, name in enumerate(names)}
    if status in ("complete", "interrupted") and steps >= 2:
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
    result = Result(channels, summary, Path(out) if out is not None else None)
    if out is not None:
        write_summary(Path(out) / "summary.json", summary)
    if status == "diverged":
        err = DivergedError(reason)
        err.result = result
        raise err
    if status == "failed":
        raise RunFailed(reason, result)
    return result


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
