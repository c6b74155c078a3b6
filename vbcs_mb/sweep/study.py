"""A whole sweep as ``vbcs sweep`` and :func:`vbcs_mb.api.sweep` run it: the options checked, the
plan, the runs (on a process pool, here, on Dask, or by the exact modal fast path) and the plots.

>>> where(None, 0), where(None, 2), where("tcp://h:8786", None)
('this process', '2 local worker processes', 'Dask cluster tcp://h:8786')
"""

from __future__ import annotations

import os

from .grid import SweepError


def where(scheduler, workers) -> str:
    """Where a sweep's runs go, as the progress line says it."""
    if scheduler is not None:
        return f"Dask cluster {scheduler}"
    n = workers if workers is not None else (os.cpu_count() or 1)
    return "this process" if n == 0 else f"{n} local worker process{'es' if n != 1 else ''}"


def check_options(engine: str, workers, scheduler, fast: bool) -> None:
    """The options that cannot go together, refused in one line before anything is planned."""
    if workers is not None and workers < 0:
        raise SweepError(f"--workers: expected a whole number >= 0, got {workers}")
    if fast:
        if engine != "handcoded":
            raise SweepError(f"--fast solves the runs itself (exact modal superposition); drop --engine {engine}")
        if scheduler is not None or workers is not None:
            raise SweepError("--fast runs in this process: drop --workers / --scheduler")
    elif scheduler is not None and workers is not None:
        raise SweepError("--workers is for the local process pool; with --scheduler the cluster's workers run")


def sweep(scenario, axes, seeds=None, overrides=(), engine="handcoded", out="results/sweep", workers=None,
          scheduler=None, progress=False, drop_timeseries=False, fast=False, plots=False, log=None):
    """Plan and run the sweep of ``scenario`` (a file) over ``axes`` ([(key, [values])]); a
    :class:`~vbcs_mb.sweep.core.SweepResult` (``plots``: daf.png and deck_acceleration.png when asked for
    and not interrupted). ``fast``: moving-force vehicles solved as exact modal oscillators in this process
    (:mod:`vbcs_mb.sweep.fast`; sweep.csv only). ``log(line)`` gets one line before the runs start."""
    from .core import plan, run_sweep
    from .plots import plot

    check_options(engine, workers, scheduler, fast)
    if fast:
        from ..threads import pin
        from .fast import ENGINE, run_fast

        pin()
        pl = plan(scenario, axes, seeds, list(overrides), ENGINE, out, keep=True)
        if log:
            log(f"sweep: {len(pl.points)} runs of {scenario}, fast path; results in {out}/")
        res = run_fast(pl, progress=progress)
    else:
        pl = plan(scenario, axes, seeds, list(overrides), engine, out, drop_timeseries)
        if log:
            log(f"sweep: {len(pl.points)} runs of {scenario} on {where(scheduler, workers)}; results in {out}/")
        res = run_sweep(pl, workers=workers if workers is not None else (os.cpu_count() or 1), scheduler=scheduler,
                        progress=progress)
    if plots and not res.interrupted:
        res.plots = plot(out)
    return res
