"""Pacing and stopping a loop: the wall clock, the signals, the interlocks.

:class:`Pacer` paces a loop to the wall clock at dt (``--realtime``), :class:`Signals` counts
SIGINT / SIGTERM so a loop can stop cleanly, :class:`StopRun` is how a driver stops a run
safely. They sit below the run loop (:mod:`vbcs_mb.run`) and the hybrid loop (the gate's safe
ramp is paced and stopped the same way), and need nothing of either.
"""

from __future__ import annotations

import gc
import os
import signal
import threading
import time

import numpy as np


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


class RealTime:
    """The calling thread in real time while active: the garbage collector paused (a collection stalls
    for milliseconds) and, where the OS allows it, the thread under SCHED_FIFO (priority 10), so a
    loaded machine's other work cannot keep it waiting for a time slice. ``enter()`` / ``leave()``
    (idempotent) from the same thread; the paced loop (:class:`Pacer`) and the lab emulator's
    paced session use it."""

    PRIORITY = 10

    def __init__(self):
        self.active, self.scheduler, self._gc = False, "default", True

    def enter(self) -> "RealTime":
        if not self.active:
            self.active, self._gc = True, gc.isenabled()
            gc.disable()
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.PRIORITY))
                self.scheduler = "SCHED_FIFO"
            except (AttributeError, OSError):
                self.scheduler = "default"
        return self

    def leave(self) -> None:
        if self.active:
            if self.scheduler == "SCHED_FIFO":
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            if self._gc:
                gc.enable()
            self.active = False

    def describe(self) -> str:
        return f"under {self.scheduler} scheduling, garbage collector paused"


class Pacer:
    """Paces a loop to the wall clock at dt; records each step's latency and the overruns.

    Step k (from 1) is due at t0 + (k - 1) dt and overruns if it ends after t0 + k dt.
    It sleeps until 0.4 ms before a step is due and spins the rest (sleep wakes late by
    tens of microseconds, more on a loaded machine); the loop runs in :class:`RealTime`
    (the garbage collector paused and, where the OS allows it, under SCHED_FIFO).
    """

    spin = 4e-4

    def __init__(self, dt: float, n: int):
        # the latencies, grown as steps are done (n is at most the steps: a ramp's bound may be far more)
        self.dt, self.latency, self.overruns = dt, np.zeros(min(max(int(n), 1), 1 << 16)), 0
        self.t0 = None
        self.late_max, self.end = 0.0, None  # s: the most a step ended after its deadline; the last step's end
        self._rt = RealTime()

    @property
    def scheduler(self) -> str:
        return self._rt.scheduler

    def __enter__(self):
        self._rt.enter()
        return self

    def __exit__(self, *exc):
        self._rt.leave()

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
        if k > len(self.latency):
            self.latency = np.concatenate([self.latency, np.zeros(max(k, 2 * len(self.latency)) - len(self.latency))])
        self.latency[k - 1] = end - started
        late = end - (self.t0 + k * self.dt)
        if late > 0:
            self.overruns += 1
            self.late_max = max(self.late_max, late)
        self.end = end

    def report(self, steps: int) -> dict:
        """What was paced and how late: ``steps`` at ``dt`` (s); ``overruns`` (steps that ended after their
        deadline t0 + k dt) and their fraction; ``latency_*_us``: each step's work, from its due time (or
        from when the previous one ended, if late) to its end; ``late_max_ms``: the most a step ended after
        its deadline; ``elapsed_s``: the wall clock from the first step's due time to the last one's end
        (at least (steps - 1) dt); ``pace``: simulated over elapsed time (about 1: it kept real time; 0.5: it
        ran at half speed)."""
        lat = self.latency[:steps] * 1e6 if steps else np.zeros(1)
        elapsed = (self.end - self.t0) if steps and self.end is not None else 0.0
        return {"dt": self.dt, "steps": steps, "overruns": self.overruns,
                "overrun_fraction": self.overruns / steps if steps else 0.0, "scheduler": self.scheduler,
                "latency_p50_us": float(np.percentile(lat, 50)), "latency_p99_us": float(np.percentile(lat, 99)),
                "latency_max_us": float(lat.max()), "late_max_ms": self.late_max * 1e3, "elapsed_s": elapsed,
                "pace": steps * self.dt / elapsed if elapsed > 0 else None}
