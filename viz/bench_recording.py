"""How much a rerun recording slows a run, measured like ``vbcs run``: one fresh process per run.

    python viz/bench_recording.py scenarios/case2.toml --repeat 9

Each repetition runs, in rotating order so all see the same machine load, a new Python
process that loads the scenario, builds the engine and simulates (what ``vbcs run``
does), in three ways:

* ``plain``: ``simulate(engine, out, Provenance.of(scenario))``;
* ``in-process``: ``rec = Recorder.for_engine(path, engine)`` after the engine is built,
  ``simulate(..., on_step=rec.on_step)``, ``rec.close()`` (pays ``import rerun``);
* ``background``: ``rec = Recorder(path, setup, background=True)`` *before* the engine is
  built (its writer process imports rerun meanwhile), ``rec.start(engine)``, then the same.

Reported: best and median wall time of the whole process, its CPU time (with the writer
process's), and inside the process the time of ``simulate`` plus the recorder calls.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MODES = ("plain", "in-process", "background")


def child(mode, scenario_path, out, rrd, overrides) -> dict:
    """One run as ``vbcs run`` would do it; returns timings (s) of its parts."""
    t0 = time.perf_counter()
    from vbcs_mb.engines import make_engine
    from vbcs_mb.provenance import Provenance
    from vbcs_mb.run import simulate
    from vbcs_mb.scenario.loader import load

    scenario = load(scenario_path, overrides)
    setup = scenario.to_setup()
    rec = None
    if mode == "background":
        from vbcs_mb.record import Recorder

        rec = Recorder(rrd, setup, background=True)
    engine = make_engine("handcoded", setup)
    t1 = time.perf_counter()
    if mode == "in-process":
        from vbcs_mb.record import Recorder

        rec = Recorder.for_engine(rrd, engine)
    elif rec is not None:
        rec.start(engine)
    try:
        s = simulate(engine, out, Provenance.of(scenario), on_step=rec.on_step if rec else None)
    finally:
        if rec is not None:
            rec.close()
    t2 = time.perf_counter()
    return {"setup": t1 - t0, "run": t2 - t1, "engine": s["wall_time"], "steps": s["steps"],
            "channels": len(engine.channel_names)}


def bench(scenario_path, overrides=(), repeat=9) -> dict:
    wall = {m: [] for m in MODES}
    cpu = {m: [] for m in MODES}
    inner = {m: [] for m in MODES}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i in range(repeat):
            for mode in MODES[i % 3:] + MODES[: i % 3]:
                cmd = [sys.executable, __file__, "--child", mode, str(scenario_path), "--out", str(tmp / mode),
                       "--rrd", str(tmp / f"{mode}.rrd")] + [f"--set={o}" for o in overrides]
                r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                res = subprocess.run(cmd, capture_output=True, text=True, check=True)
                wall[mode].append(time.perf_counter() - t0)
                r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu[mode].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
                inner[mode].append(json.loads(res.stdout.strip().splitlines()[-1]))
        size = (tmp / "in-process.rrd").stat().st_size
    return {"wall": wall, "cpu": cpu, "inner": inner, "rrd_bytes": size}


def report(r, scenario, repeat) -> str:
    first = r["inner"]["plain"][0]
    lines = [f"{scenario}: {first['steps']} steps, {first['channels']} channels, {repeat} runs of each; "
             f"recording {r['rrd_bytes'] / 1e6:.1f} MB",
             f"engine stepping alone (summary wall_time): best {min(x['engine'] for x in r['inner']['plain']):.3f} s"]
    series = {"whole process, wall": r["wall"], "whole process, CPU (incl. writer process)": r["cpu"],
              "simulate + recorder calls, wall": {m: [x["run"] for x in r["inner"][m]] for m in MODES}}
    for what, d in series.items():
        for stat_name, stat in (("best", min), ("median", statistics.median)):
            p = stat(d["plain"])
            parts = [f"plain {p:.3f} s"] + [f"{m} {stat(d[m]):.3f} s (+{stat(d[m]) - p:.3f} s, "
                                            f"{100 * (stat(d[m]) - p) / p:+.1f} %)" for m in MODES[1:]]
            lines.append(f"{what}, {stat_name}: " + "; ".join(parts))
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--rrd", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.child:
        print(json.dumps(child(a.child, a.scenario, a.out, a.rrd, a.overrides)))
        return 0
    print(report(bench(a.scenario, a.overrides, a.repeat), a.scenario, a.repeat))
    return 0


if __name__ == "__main__":
    sys.exit(main())
