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


class Pacer:
    """Paces a loop to the wall clock at dt; records each step's latency and the overruns.

    Step k (from 1) is due at t0 + (k - 1) dt and overruns if it ends after t0 + k dt.
    It sleeps until 0.4 ms before a step is due and spins the rest (sleep wakes late by
    tens of microseconds, more on a loaded machine); the loop runs with the garbage
    collector paused and, where the OS allows it, under SCHED_FIFO.
    """

    spin = 4e-4

    def __init__(self, dt: float, n: int):
        # the latencies, grown as steps are done (n is at most the steps: a ramp's bound may be far more)
        self.dt, self.latency, self.overruns = dt, np.zeros(min(max(int(n), 1), 1 << 16)), 0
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
        if k > len(self.latency):
            self.latency = np.concatenate([self.latency, np.zeros(max(k, 2 * len(self.latency)) - len(self.latency))])
        self.latency[k - 1] = end - started
        if end > self.t0 + k * self.dt:
            self.overruns += 1

    def report(self, steps: int) -> dict:
        lat = self.latency[:steps] * 1e6 if steps else np.zeros(1)
        return {"dt": self.dt, "steps": steps, "overruns": self.overruns, "scheduler": self.scheduler,
                "latency_p50_us": float(np.percentile(lat, 50)), "latency_p99_us": float(np.percentile(lat, 99)),
                "latency_max_us": float(lat.max())}
