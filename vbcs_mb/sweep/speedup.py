"""Pool speed-up benchmark: the same 40-run sweep on 1 and on 2 local worker processes.

``python -m vbcs_mb.sweep --bench [--runs 40] [--workers 1,2] [--repeat R] [--keep DIR]``

The workload is the HSLM-A1 speed sweep of scenarios/hslm_a1.toml (one 20 m span,
50 moving axle forces, 100 km/h upwards in 5 km/h steps, 5-15 s crossings at
dt = 1 ms), written self-contained into a temporary folder (the train inline as
``moving_force`` axles), each configuration into a fresh output folder. The time
is the wall clock of the whole sweep as a user sees it: process start-up, imports,
every run with its files, sweep.csv. Not a timed test: it prints the numbers, and
exits 1 if the speed-up of the largest worker count over one worker is below
``--target`` (1.6 by default). Before and after the sweeps it measures what the machine
itself offers at that moment (:func:`machine_speedup`: the same pure-Python loop in N
processes at once against one after the other), so that a shared, busy machine is not
mistaken for a slow pool.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

SCENARIO = """\
# vbcs_mb.sweep --bench: HSLM-A1 over one 20 m span (as scenarios/hslm_a1.toml)
[bridge]
spans = 1
span_length = 20.0
mass_per_length = 15000.0
EI = 1.6e10
damping_ratio = 0.01
elements_per_span = 20

[vehicle]
model = "moving_force"
loads = {loads}
positions = {positions}

[run]
speed_kmh = 200.0
dt = 0.001

[roughness]
class = "none"
"""


def write_scenario(folder: Path) -> Path:
    from ..vehicle.hslm import axles

    loads, positions = axles("A1")
    path = Path(folder) / "bench_hslm_a1.toml"
    path.write_text(SCENARIO.format(loads=repr(loads), positions=repr(positions)))
    return path


def _burn(n: int) -> int:
    s = 0
    for i in range(n):
        s += i * i
    return s


def machine_speedup(workers: int = 2, n: int = 15_000_000) -> float:
    """What the machine gives right now: the speed-up of ``workers`` processes running a
    pure-Python loop each over running the same loops one after the other (1.0 means the
    other cores are busy with someone else's work; ~``workers`` on an idle machine)."""
    import multiprocessing as mp

    t0 = time.perf_counter()
    for _ in range(workers):
        _burn(n)
    serial = time.perf_counter() - t0
    ctx = mp.get_context("spawn")
    procs = [ctx.Process(target=_burn, args=(n,)) for _ in range(workers)]
    from .executors import without_main

    t0 = time.perf_counter()
    with without_main():
        for p in procs:
            p.start()
    for p in procs:
        p.join()
    return serial / (time.perf_counter() - t0)


def bench(runs=40, workers=(1, 2), keep=None, progress=True, repeat=1) -> dict:
    """Time the sweep for each worker count, ``repeat`` rounds taking the worker counts in
    turn (1, 2, 1, 2, ...); return {workers: best seconds}."""
    from .core import plan, run_sweep

    speeds = [100 + 5 * i for i in range(runs)]
    times = {}
    with tempfile.TemporaryDirectory(prefix="vbcs-bench-") as tmp:
        if keep:  # a fresh folder of its own inside --keep: nothing there is ever removed or reused
            Path(keep).mkdir(parents=True, exist_ok=True)
            base = Path(tempfile.mkdtemp(prefix="vbcs-bench-", dir=keep))
        else:
            base = Path(tmp)
        scenario = write_scenario(base)
        for r in range(repeat):
            for n in workers:
                out = base / f"workers{n}-round{r + 1}"
                pl = plan(scenario, [("run.speed_kmh", speeds)], out=out, drop_timeseries=True)
                t0 = time.perf_counter()
                res = run_sweep(pl, workers=n, progress=progress)
                dt = time.perf_counter() - t0
                times[n] = min(dt, times.get(n, dt))
                if res.failed or res.executed != runs:
                    raise RuntimeError(f"bench sweep with {n} workers: {res.executed} runs, {res.failed} failed")
                print(f"round {r + 1}: {n} worker(s): {runs} runs in {dt:.2f} s ({runs / dt:.2f} runs/s)",
                      flush=True)
    return times
