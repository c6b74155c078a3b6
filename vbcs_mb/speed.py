"""``vbcs bench``: what a user waits for, measured on this machine, in one run.

Five figures (the rows of issue 15's table), each best and median of ``--repeat`` runs:

1. **stepping**, hand-coded Case 2: the time loop alone (a fresh engine each repeat, its
   build timed apart) as ``vbcs run`` steps it (:meth:`engine.advance` blocks) and step by
   step (``step()`` + ``sample()``, the hybrid loop's way); us/step and real-time factor;
2. and 3. **whole command**: ``vbcs run scenarios/case2.toml`` and ``case1.toml`` in a fresh
   process (start-up, imports, build, stepping, summary, files), wall time and the CPU time
   of the process (user + system: on a shared machine the wall time also holds the waits
   for a core);
4. **sweep throughput**: an HSLM speed sweep, every train, ``--no-timeseries``, on
   ``--workers`` local processes, as a fresh ``vbcs sweep``: runs per second;
5. **the Exudyn reference**, Case 2, stepping: us/step and real-time factor.

Before and after, the machine: cores, processor, load average. The per-case table of
every engine's stepping (today's ``vbcs bench``) comes first. Benchmarks, not tests: they
print numbers and never fail on them.
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .engines import ENGINES, make_engine
from .errors import VbcsError
from .scenario.loader import load

TRAINS = ",".join(f"A{i}" for i in range(1, 11))


def machine() -> str:
    """Cores, processor and load average now, in one line."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load_avg = "load average %.2f, %.2f, %.2f (1, 5, 15 min)" % os.getloadavg() if hasattr(os, "getloadavg") else ""
    return f"{os.cpu_count()} cores, {model}, Python {platform.python_version()}; {load_avg}"


def _stats(values) -> tuple:
    return min(values), statistics.median(values)


def time_engine(engine_name: str, setup, repeat: int = 3, blocks: bool = False) -> dict:
    """The stepping loop of a fresh engine, ``repeat`` times: step by step (step + sample) or, with
    ``blocks``, as the run loop does it (advance, 500 steps a call) where the engine can."""
    n = setup.n_steps
    walls, cpus, builds, info = [], [], [], {}
    for _ in range(repeat):
        t0 = time.perf_counter()
        engine = make_engine(engine_name, setup)
        t1, c1 = time.perf_counter(), time.process_time()
        if blocks and hasattr(engine, "advance"):
            rows = np.empty((n, 1 + len(engine.channel_names)))
            for k in range(0, n, 500):
                engine.advance(min(500, n - k), rows[k:k + 500])
        else:
            for _ in range(n):
                engine.step()
                engine.sample()
        walls.append(time.perf_counter() - t1)
        cpus.append(time.process_time() - c1)
        builds.append(t1 - t0)
        info = engine.describe()
        engine.close()
    best, median = _stats(walls)
    return {"steps": n, "dt": setup.dt, "wall": best, "wall_median": median, "cpu": min(cpus),
            "build": min(builds), "us_per_step": best / n * 1e6, "us_per_step_median": median / n * 1e6,
            "cpu_us_per_step": min(cpus) / n * 1e6, "real_time_factor": n * setup.dt / best,
            "integrator": info.get("integrator")}


def _children_cpu() -> float:
    try:
        import resource
    except ImportError:  # Windows
        return float("nan")
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def time_command(argv, repeat: int = 5, cwd=None) -> dict:
    """A fresh ``python -m vbcs_mb.cli ARGV`` process, ``repeat`` times: wall and CPU (s)."""
    walls, cpus = [], []
    for _ in range(repeat):
        c0, t0 = _children_cpu(), time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", *argv], cwd=cwd, capture_output=True, text=True,
                           timeout=3600)
        walls.append(time.perf_counter() - t0)
        cpus.append(_children_cpu() - c0)
        if p.returncode != 0:
            raise VbcsError(f"vbcs bench: `vbcs {' '.join(argv)}` failed: {p.stderr.strip().splitlines()[-1:]}")
    (best, median), (cbest, cmedian) = _stats(walls), _stats(cpus)
    return {"wall": best, "wall_median": median, "cpu": cbest, "cpu_median": cmedian}


def whole_run(scenario: Path, repeat: int) -> dict:
    """``vbcs run SCENARIO`` as a user types it, into a temporary folder (warmed once first, so a
    fresh install's one-off numba compilation is not in the figure: it is cached after)."""
    with tempfile.TemporaryDirectory(prefix="vbcs-bench-") as tmp:
        argv = ["run", str(scenario), "--out", str(Path(tmp) / "out")]
        time_command(argv, 1)
        return time_command(argv, repeat)


def sweep_throughput(scenario: Path, speeds: str, trains: str, workers: int, repeat: int = 1) -> dict:
    """``vbcs sweep SCENARIO --param vehicle.train --values TRAINS --param run.speed_kmh --values
    SPEEDS --no-timeseries`` on ``workers`` processes, in fresh folders: runs per second."""
    from .sweep.grid import parse_values

    runs = len(parse_values(trains)) * len(parse_values(speeds))
    walls, cpus = [], []
    for _ in range(repeat):
        with tempfile.TemporaryDirectory(prefix="vbcs-bench-") as tmp:
            r = time_command(["sweep", str(scenario), "--param", "vehicle.train", "--values", trains,
                              "--param", "run.speed_kmh", "--values", speeds, "--no-timeseries", "--no-plots",
                              "--quiet", "--workers", str(workers), "--out", str(Path(tmp) / "sweep")], 1)
        walls.append(r["wall"])
        cpus.append(r["cpu"])
    best, median = _stats(walls)
    return {"runs": runs, "workers": workers, "wall": best, "wall_median": median, "cpu": min(cpus),
            "runs_per_s": runs / best}


def bench(args) -> int:
    folder = Path(args.scenarios) if args.scenarios else Path("scenarios")
    engines = args.engine or list(ENGINES)
    print(f"machine: {machine()}\n")
    print("| case | engine | integrator | steps | dt (ms) | build (s) | us/step | real-time factor |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    step = {}
    for case in args.cases.split(","):
        setup = load(folder / f"{case}.toml").to_setup()
        for name in engines:
            try:
                r = time_engine(name, setup, args.repeat)
            except VbcsError as e:
                print(f"| {case} | {name} | - | - | - | - | - | {e} |")
                continue
            step[case, name] = r
            print(f"| {case} | {name} | {r['integrator']} | {r['steps']} | {r['dt'] * 1e3:g} | {r['build']:.2f} | "
                  f"{r['us_per_step']:.1f} | {r['real_time_factor']:.1f}x |", flush=True)
    if args.hybrid:
        hybrid_realtime(folder, args.cases.split(","))
    if not args.table:
        return 0
    print("\n" + table(folder, args, step))
    print(f"\nmachine after: {machine()}")
    return 0


def table(folder: Path, args, step: dict) -> str:
    """The five rows of issue 15, measured now."""
    rep = args.repeat
    rows = ["| measure | best | median | CPU (best) |", "| --- | --- | --- | --- |"]
    case2 = load(folder / "case2.toml").to_setup()
    b = time_engine("handcoded", case2, rep, blocks=True)
    s = step.get(("case2", "handcoded")) or time_engine("handcoded", case2, rep)
    rows.append(f"| Case 2 stepping, hand-coded, `vbcs run`'s blocks | {b['us_per_step']:.1f} us/step "
                f"({b['real_time_factor']:.0f}x real time) | {b['us_per_step_median']:.1f} us/step | "
                f"{b['cpu_us_per_step']:.1f} us/step |")
    rows.append(f"| Case 2 stepping, hand-coded, step by step (the hybrid loop's) | {s['us_per_step']:.1f} us/step "
                f"({s['real_time_factor']:.0f}x) | {s['us_per_step_median']:.1f} us/step | "
                f"{s['cpu_us_per_step']:.1f} us/step |")
    for case in ("case2", "case1"):
        w = whole_run(folder / f"{case}.toml", args.command_repeat)
        rows.append(f"| `vbcs run scenarios/{case}.toml`, whole command | {w['wall']:.2f} s | "
                    f"{w['wall_median']:.2f} s | {w['cpu']:.2f} s |")
        print(f"measured: {case} whole command {w['wall']:.2f} s", file=sys.stderr, flush=True)  # progress
    if args.workers > 0:
        sw = sweep_throughput(folder / "hslm_a1.toml", args.sweep_speeds, args.sweep_trains, args.workers)
        rows.append(f"| HSLM {args.sweep_trains.split(',')[0]}-{args.sweep_trains.split(',')[-1]}, "
                    f"{args.sweep_speeds} km/h ({sw['runs']} runs, `--no-timeseries`, {sw['workers']} workers) | "
                    f"{sw['wall']:.1f} s ({sw['runs_per_s']:.1f} runs/s) | - | {sw['cpu']:.1f} s |")
    if "exudyn" in ENGINES and ("case2", "exudyn") in step:
        x = step["case2", "exudyn"]
        rows.append(f"| Exudyn reference, Case 2 | {x['us_per_step']:.0f} us/step ({x['real_time_factor']:.1f}x "
                    f"real time) | {x['us_per_step_median']:.0f} us/step | {x['cpu_us_per_step']:.0f} us/step |")
    return "\n".join(rows)


def hybrid_realtime(folder, cases) -> None:
    """The hybrid loop paced to the wall clock (virtual lab, hand-coded engine): latency per step."""
    from .api import hybrid

    print("\n| case | hybrid, --realtime | dt (ms) | steps | latency p50 (us) | p99 (us) | max (us) | overruns |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    from .record.live import LiveOptions
    from .view import free_port

    for case in cases:
        for comp, live in (("none", False), ("inverse", False), ("inverse", True)):
            opts = LiveOptions("127.0.0.1", free_port(), free_port()) if live else None
            # live: served, no viewer connected (drawing is its cost); the address is not printed
            r = hybrid(folder / f"{case}.toml", compensation=comp, realtime=True, reference=False, live=opts,
                       log=lambda line: None).summary
            r = r["timing"]["realtime"]
            comp = comp + (", live view" if live else "")
            print(f"| {case} | {comp} | {r['dt'] * 1e3:g} | {r['steps']} | {r['latency_p50_us']:.0f} | "
                  f"{r['latency_p99_us']:.0f} | {r['latency_max_us']:.0f} | {r['overruns']} "
                  f"({100 * r['overruns'] / r['steps']:.2f} %) |", flush=True)

