"""``vbcs bench``: what a user waits for, measured on this machine, in one run.

First the per-case table of every engine's stepping, then the ratio rows, each against its
target (:data:`TARGETS`), each best and median of ``--repeat`` (stepping) or
``--command-repeat`` (whole commands) runs, CPU time (user + system) beside the wall time:

1. **whole command / import floor**: ``vbcs run scenarios/case2.toml`` and ``case1.toml`` in a
   fresh process (start-up, imports, build, stepping, summary, files) against a fresh
   interpreter that only imports the numerical stack a run needs (:data:`FLOOR`), taken in turn;
   the ratio is what the toolkit adds to what any program using that stack pays; each with its
   verification (the default: the runs at halved steps are the command's work) and as one solve
   (``run.verify = "off"``);
2. **first run**: ``vbcs run scenarios/case1.toml`` on an empty numba cache (every kernel
   compiles, as after ``pip install``);
3. **stepping**, hand-coded Case 2: the time loop alone (a fresh engine each repeat, its build
   timed apart) as ``vbcs run`` steps it (:meth:`engine.advance` blocks) and step by step
   (``step()`` + ``sample()``, the hybrid loop's way): us/step and real-time factor;
4. **the Exudyn reference**, Case 2, stepping, the same way;
5. **verification cost**: the whole commands of 1., with their verification over one solve (the
   same interleaved runs): the ratio is what measuring a run's own error costs;
6. **sweep throughput**: an HSLM speed sweep, every train, ``--no-timeseries``, on
   ``--workers`` local processes, as a fresh ``vbcs sweep``: runs per second.

Before and after, the machine: cores, processor, load average. Benchmarks, not tests: they
print numbers and never fail on them (a target missed says "NOT met").
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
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


# What `vbcs run` imports of the numerical stack (tests/test_bench.py checks that a run imports
# nothing else outside the standard library and this package): the floor of a whole command.
FLOOR = ("numpy", "scipy.linalg", "scipy.sparse", "numba")
# one BLAS thread, as the CLI sets before numpy loads (vbcs_mb/cli/__init__.py)
_ONE_THREAD = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}


def _once(cmd, cwd=None, env=None) -> tuple:
    """Wall and CPU time (s) of one fresh process; a failure raises."""
    c0, t0 = _children_cpu(), time.perf_counter()
    p = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=3600,
                       env={**os.environ, **_ONE_THREAD, **(env or {})})
    wall, cpu = time.perf_counter() - t0, _children_cpu() - c0
    if p.returncode != 0:
        raise VbcsError(f"vbcs bench: `{' '.join(map(str, cmd))}` failed: {p.stderr.strip().splitlines()[-1:]}")
    return wall, cpu


def _summary(walls, cpus) -> dict:
    (best, median), (cbest, cmedian) = _stats(walls), _stats(cpus)
    return {"wall": best, "wall_median": median, "cpu": cbest, "cpu_median": cmedian}


def vbcs_command() -> list:
    """The ``vbcs`` command as a user types it: the console script that pip installed beside this interpreter
    (``bin/vbcs``; ``Scripts\\vbcs.exe`` on Windows), or ``python -m vbcs_mb.cli`` where there is none (a
    source tree on ``PYTHONPATH``). Both import :mod:`vbcs_mb.cli` and call its ``console``; the script skips
    ``runpy``'s search for the module."""
    here = Path(sys.executable).parent
    for name in ("vbcs", "vbcs.exe"):
        if (here / name).is_file():
            return [str(here / name)]
    return [sys.executable, "-m", "vbcs_mb.cli"]


def time_command(argv, repeat: int = 5, cwd=None, env=None) -> dict:
    """A fresh ``vbcs ARGV`` process (:func:`vbcs_command`), ``repeat`` times: wall and CPU (s)."""
    runs = [_once([*vbcs_command(), *argv], cwd, env) for _ in range(repeat)]
    return _summary([w for w, _ in runs], [c for _, c in runs])


OFF = 'run.verify="off"'  # one solve: the run without its verification's runs at halved steps


def floor_and_run(scenario: Path, repeat: int) -> tuple:
    """``vbcs run SCENARIO`` as a user types it (into a temporary folder: with its verification, the default),
    the same with ``run.verify = "off"`` (one solve) and a bare interpreter importing :data:`FLOOR`, taken in
    turn (floor, run, one solve, floor, ...) so all three see the same machine; each warmed once first (a
    fresh install's one-off compilation is the first-run figure). Returns (floor, run, one solve) as
    :func:`time_command` does."""
    with tempfile.TemporaryDirectory(prefix="vbcs-bench-") as tmp:
        argv = [*vbcs_command(), "run", str(scenario), "--out", str(Path(tmp) / "out")]
        one = argv[:-1] + [str(Path(tmp) / "one"), "--set", OFF]
        floor_cmd = [sys.executable, "-c", "import " + ", ".join(FLOOR)]
        _once(argv)
        _once(one)
        runs = [(_once(floor_cmd), _once(argv), _once(one)) for _ in range(repeat)]
    return tuple(_summary([r[i][0] for r in runs], [r[i][1] for r in runs]) for i in range(3))


def whole_run(scenario: Path, repeat: int, overrides=()) -> dict:
    """``vbcs run SCENARIO [--set ...]`` into a temporary folder, warmed once first."""
    with tempfile.TemporaryDirectory(prefix="vbcs-bench-") as tmp:
        argv = ["run", str(scenario), "--out", str(Path(tmp) / "out")] + [a for o in overrides for a in ("--set", o)]
        time_command(argv, 1)
        return time_command(argv, repeat)


def first_run(scenario: Path, timeout: float = 600.0) -> dict:
    """``vbcs run SCENARIO`` on an empty numba cache (``NUMBA_CACHE_DIR`` a new folder, as on the first
    run after ``pip install``), once, as a user gets it (a small run steps in plain Python while the
    kernels compile in the background); ``compiled``: seconds from its start until that background
    compile ended (the next run loads them), None if the run compiled them itself."""
    with tempfile.TemporaryDirectory(prefix="vbcs-bench-") as tmp:
        cache = Path(tmp) / "numba-cache"
        t0 = time.perf_counter()
        r = time_command(["run", str(scenario), "--out", str(Path(tmp) / "out")], 1,
                         env={"NUMBA_CACHE_DIR": str(cache), "VBCS_KERNELS": ""})
        r["compiled"] = None
        for pid_file in cache.rglob("vbcs-warm.pid"):
            while pid_file.exists() and time.perf_counter() - t0 < timeout:
                time.sleep(0.1)
            r["compiled"] = time.perf_counter() - t0
        return r


def verification_cost(on: dict, off: dict) -> dict:
    """The verification's cost from the interleaved runs of :func:`floor_and_run`: with it / one solve."""
    return {"ratio": on["wall_median"] / off["wall_median"], "cpu_ratio": on["cpu"] / off["cpu"]}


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


@dataclass(frozen=True)
class BenchOptions:
    """What ``vbcs bench`` measures (its options, as plain values; :func:`vbcs_mb.api.bench`)."""

    engine: tuple | None = None  # engines to time (None: every registered one)
    cases: str = "case1,case2"  # scenario names in ``scenarios``
    repeat: int = 3  # repetitions of each stepping figure
    command_repeat: int = 5  # repetitions of each whole command
    scenarios: str | None = None  # folder of the scenarios (None: ./scenarios)
    hybrid: bool = False  # also the hybrid loop in --realtime
    table: bool = True  # False: only the stepping table
    first_run: bool = True  # the first run on an empty numba cache
    workers: int = 2  # the sweep figure's worker processes (0: skip it)
    sweep_speeds: str = "100:300:20"
    sweep_trains: str = ",".join(f"A{i}" for i in range(1, 11))


def bench(args: BenchOptions) -> dict:
    """Run the benchmark, printing its tables as it goes; returns {"stepping": [{case, engine, ...}, ...],
    "table": the ratio rows as markdown, or None without ``table``}."""
    os.environ.setdefault("VBCS_KERNELS", "compiled")  # every figure but the first run's: the compiled kernels
    folder = Path(args.scenarios) if args.scenarios else Path("scenarios")
    engines = args.engine or list(ENGINES)
    print(f"machine: {machine()}\n")
    from .bytecode import bytecode_cached

    if not bytecode_cached():  # every fresh process compiles the package from source: part of each whole command
        print("note: this package's bytecode is not cached (an editable install under PYTHONDONTWRITEBYTECODE, or a "
              "read-only one): each whole command below compiles its modules from source (~0.15 s); "
              "`python -m vbcs_mb.warmup` writes it, as pip does for an installed package\n")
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
    rows = [{"case": case, "engine": name, **r} for (case, name), r in step.items()]
    if not args.table:
        return {"stepping": rows, "table": None}
    text = table(folder, args, step)
    print("\n" + text)
    print(f"\nmachine after: {machine()}")
    return {"stepping": rows, "table": text}


TARGETS = {"ratio": 1.3, "first": 5.0, "blocks": 200.0, "step": 100.0, "exudyn": 3.0, "verify": 2.0}


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def table(folder: Path, args: BenchOptions, step: dict) -> str:
    """The ratio rows (each against its target: :data:`TARGETS`), then the sweep's throughput."""
    T = TARGETS
    rep = args.repeat
    rows = ["| measure | best | median | CPU (best) | target |", "| --- | --- | --- | --- | --- |"]
    costs = {}
    for case in ("case2", "case1"):
        f, w, one = floor_and_run(folder / f"{case}.toml", args.command_repeat)
        costs[case] = (w, one)
        cost = verification_cost(w, one)["ratio"]
        for what, r in (("", w), (", one solve (`run.verify = \"off\"`)", one)):
            ratio, cratio = r["wall"] / f["wall"], r["cpu"] / f["cpu"]
            # the target is the one solve's; a verified run's is it times the verification's cost (its own row)
            limit = T["ratio"] if what else T["ratio"] * cost
            target = f"<= {T['ratio']}" if what else f"<= {T['ratio']} x the verification's {cost:.2f} = {limit:.2f}"
            rows.append(f"| `vbcs run scenarios/{case}.toml`{what} / import floor (`import {', '.join(FLOOR)}`) | "
                        f"{r['wall']:.2f} s / {f['wall']:.2f} s = **{ratio:.2f}** | "
                        f"{r['wall_median']:.2f} s / {f['wall_median']:.2f} s = "
                        f"{r['wall_median'] / f['wall_median']:.2f} | {r['cpu']:.2f} s / {f['cpu']:.2f} s = {cratio:.2f} | "
                        f"{target} ({_met(ratio <= limit)}) |")
        print(f"measured: {case} whole command {w['wall']:.2f} s ({one['wall']:.2f} s one solve), floor "
              f"{f['wall']:.2f} s", file=sys.stderr, flush=True)  # progress
    if args.first_run:
        r = first_run(folder / "case1.toml")
        bg = "" if r["compiled"] is None else f"; kernels compiled in the background {r['compiled']:.0f} s after its start"
        rows.append(f"| first `vbcs run scenarios/case1.toml` (empty numba cache) | {r['wall']:.1f} s{bg} | - | "
                    f"{r['cpu']:.1f} s | <= {T['first']:g} s ({_met(r['wall'] <= T['first'])}) |")
        print(f"measured: first run {r['wall']:.1f} s", file=sys.stderr, flush=True)
    case2 = load(folder / "case2.toml").to_setup()
    b = time_engine("handcoded", case2, rep, blocks=True)
    s = step.get(("case2", "handcoded")) or time_engine("handcoded", case2, rep)
    for name, r, t in (("`vbcs run`'s blocks", b, T["blocks"]), ("step by step (the hybrid loop's)", s, T["step"])):
        rows.append(f"| Case 2 stepping, hand-coded, {name} | {r['us_per_step']:.1f} us/step "
                    f"(**{r['real_time_factor']:.0f}x** real time) | {r['us_per_step_median']:.1f} us/step | "
                    f"{r['cpu_us_per_step']:.1f} us/step ({r['steps'] * r['dt'] / r['cpu']:.0f}x) | "
                    f">= {t:g}x ({_met(r['real_time_factor'] >= t)}) |")
    if "exudyn" in ENGINES and ("case2", "exudyn") in step:
        x = step["case2", "exudyn"]
        rows.append(f"| Exudyn reference, Case 2 | {x['us_per_step']:.0f} us/step (**{x['real_time_factor']:.1f}x** "
                    f"real time) | {x['us_per_step_median']:.0f} us/step | {x['cpu_us_per_step']:.0f} us/step "
                    f"({x['steps'] * x['dt'] / x['cpu']:.1f}x) | >= {T['exudyn']:g}x "
                    f"({_met(x['real_time_factor'] >= T['exudyn'])}) |")
    for case, (w, one) in costs.items():
        v = verification_cost(w, one)
        rows.append(f"| the verification's cost on {case.replace('case', 'Case ')} (with it / one solve, interleaved "
                    f"runs) | - | **{v['ratio']:.2f}x** | {v['cpu_ratio']:.2f}x | <= {T['verify']:g}x "
                    f"({_met(v['ratio'] <= T['verify'])}) |")
    if args.workers > 0:
        sw = sweep_throughput(folder / "hslm_a1.toml", args.sweep_speeds, args.sweep_trains, args.workers)
        rows.append(f"| HSLM {args.sweep_trains.split(',')[0]}-{args.sweep_trains.split(',')[-1]}, "
                    f"{args.sweep_speeds} km/h ({sw['runs']} runs, `--no-timeseries`, {sw['workers']} workers) | "
                    f"{sw['wall']:.1f} s ({sw['runs_per_s']:.1f} runs/s) | - | {sw['cpu']:.1f} s | - |")
    return "\n".join(rows)


def hybrid_realtime(folder, cases) -> None:
    """The hybrid loop paced to the wall clock (virtual lab, hand-coded engine): latency per step."""
    from .compose import hybrid_scenario

    print("\n| case | hybrid, --realtime | dt (ms) | steps | latency p50 (us) | p99 (us) | max (us) | overruns |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    from .record.live import LiveOptions
    from .view import free_port

    for case in cases:
        for comp, live in (("none", False), ("inverse", False), ("inverse", True)):
            opts = LiveOptions("127.0.0.1", free_port(), free_port(), hold=0.0) if live else None  # closed at once
            # live: served, no viewer connected (drawing is its cost); the address is not printed
            result, rec = hybrid_scenario(load(folder / f"{case}.toml"), compensation=comp, realtime=True,
                                          reference=False, live=opts, log=lambda line: None)
            rec.linger(None)
            rec.check()
            r = result.summary
            r = r["timing"]["realtime"]
            comp = comp + (", live view" if live else "")
            print(f"| {case} | {comp} | {r['dt'] * 1e3:g} | {r['steps']} | {r['latency_p50_us']:.0f} | "
                  f"{r['latency_p99_us']:.0f} | {r['latency_max_us']:.0f} | {r['overruns']} "
                  f"({100 * r['overruns'] / r['steps']:.2f} %) |", flush=True)

