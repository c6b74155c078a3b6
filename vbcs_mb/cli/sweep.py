"""``vbcs sweep``: the subcommand (registered through ``vbcs_mb.cli.PLUGINS``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..sweep.grid import SweepError, check_key, parse_values

DESCRIPTION = """\
Run a scenario over a grid of values and tabulate the results in OUT/sweep.csv.
LIST is comma-separated values (100,150,200; A1,A2) or start:stop:step (100:300:10),
which includes stop when stop lands on the grid. Several --param make a grid (the
last one varies fastest); --seeds N repeats every point with roughness.seed = 0..N-1.
Each run's own files are in OUT/runs/<id>/. Re-running the same command skips the
runs already finished, so an interrupted sweep resumes where it stopped."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from .common import study_arguments

    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--param", action="append", default=[], metavar="KEY",
                   help="swept scenario key, section.key (repeatable; each with its own --values)")
    p.add_argument("--values", action="append", default=[], metavar="LIST",
                   help="values of the matching --param: v1,v2,... or start:stop:step")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="roughness realisations per point: roughness.seed = 0..N-1 (default: the scenario's seed)")
    p.add_argument("--engine", default="handcoded", help="handcoded (default) or exudyn")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: os.cpu_count(); 0 = run in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster instead, e.g. tcp://HOST:8786 (the workers need this "
                        "package installed, no shared files: the scenario and its files travel with the tasks, "
                        "the results come back here)")
    p.add_argument("--no-timeseries", action="store_true",
                   help="delete each run's timeseries.csv once its summary is written (saves disk)")
    p.add_argument("--fast", action="store_true",
                   help="moving-force vehicles only: solve every run as exact modal oscillators in this process "
                        "(seconds for hundreds of runs; sweep.csv only, no runs/ folders; see docs/sweeps.md)")
    study_arguments(p, "sweep", "daf.png and deck_acceleration.png")


def register(subparsers) -> None:
    """Add ``vbcs sweep``."""
    p = subparsers.add_parser("sweep", help="run a scenario over a grid of values (resumable, parallel)",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=handler)


def axes_from_args(params, values) -> list:
    if len(params) != len(values):
        raise SweepError(f"each --param needs one --values (got {len(params)} --param and {len(values)} --values)")
    return [(check_key(k), parse_values(v)) for k, v in zip(params, values)]


def handler(args) -> int:
    from .. import api
    from .common import study_out

    axes = axes_from_args(args.param, args.values)
    out = study_out(args, "sweep")
    res = api.sweep(args.scenario, axes, args.seeds, args.overrides, args.engine, out, args.workers, args.scheduler,
                    progress=not args.quiet, drop_timeseries=args.no_timeseries, fast=args.fast,
                    plots=not args.no_plots, log=None if args.quiet else lambda line: print(line, file=sys.stderr))
    return report(res, out, tracebacks=not args.fast)


def report(res, out, tracebacks=True) -> int:
    """The sweep's lines: its notes, the counts and files, then what was interrupted or failed; the exit code."""
    n = len(res.plan.points)
    for note in res.notes:
        print(f"vbcs: {note}", file=sys.stderr)
    line = (f"{n} runs: {res.executed} run now, {res.skipped} already finished, {res.failed} failed; "
            f"{res.wall_time:.1f} s; table {res.csv}")
    if res.plots:
        line += "; plots " + ", ".join(str(p) for p in res.plots)
    print(line)
    if res.interrupted:
        print(f"sweep interrupted: run the same command again to finish the remaining "
              f"{n - len(res.rows)} runs", file=sys.stderr)
        return 130
    if res.failed:
        first = next(r for r in res.rows.values() if r["status"] == "failed")
        where = f" (traceback in {Path(out) / 'runs' / first['id'] / 'error.txt'})" if tracebacks else ""
        print(f"{res.failed} run(s) failed, e.g. {first['id']}: {first['error']}{where}", file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    """``python -m vbcs_mb.sweep``: the same as ``vbcs sweep``, plus ``--bench`` and ``--plot DIR``."""
    from .common import guarded

    return guarded(_main, list(sys.argv[1:] if argv is None else argv))


def _main(argv) -> int:
    if argv and argv[0] == "--bench":
        return bench_main(argv[1:])
    if argv and argv[0] == "--plot":
        from ..sweep.plots import plot

        if len(argv) != 2:
            print("usage: python -m vbcs_mb.sweep --plot DIR", file=sys.stderr)
            return 2
        for p in plot(argv[1]):
            print(p)
        return 0
    ap = argparse.ArgumentParser(prog="python -m vbcs_mb.sweep", description=DESCRIPTION
                                 + "\n\nAlso: --bench [options] (pool speed-up), --plot DIR (redraw plots).",
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return handler(ap.parse_args(argv))


def bench_main(argv) -> int:
    """``python -m vbcs_mb.sweep --bench``: the pool's speed-up (:mod:`vbcs_mb.sweep.speedup`), printed."""
    from ..sweep import speedup

    ap = argparse.ArgumentParser(prog="python -m vbcs_mb.sweep --bench", description=speedup.__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts (default 1,2)")
    ap.add_argument("--target", type=float, default=1.6, help="speed-up to reach (default 1.6)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="rounds, the worker counts in turn; the best time of each is reported (default 1)")
    ap.add_argument("--keep", default=None, help="keep the sweeps in a new folder vbcs-bench-XXXX inside this one")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    counts = [int(x) for x in args.workers.split(",")]
    before = speedup.machine_speedup(counts[-1])
    times = speedup.bench(args.runs, counts, args.keep, progress=not args.quiet, repeat=args.repeat)
    after = speedup.machine_speedup(counts[-1])
    one, top = times[counts[0]], times[counts[-1]]
    ratio = one / top
    if args.repeat > 1:
        print(f"best of {args.repeat} rounds:")
    print("| workers | runs | wall (s) | runs/s | speed-up |")
    print("| --- | --- | --- | --- | --- |")
    for n in counts:
        print(f"| {n} | {args.runs} | {times[n]:.2f} | {args.runs / times[n]:.2f} | {one / times[n]:.2f}x |")
    print(f"machine check, {counts[-1]} processes of a pure-Python loop vs one after the other: "
          f"{before:.2f}x before, {after:.2f}x after the sweeps (about {counts[-1]} on an idle machine; "
          f"less when other work shares the cores)")
    ok = ratio >= args.target
    print(f"speed-up {counts[-1]} vs {counts[0]} workers: {ratio:.2f}x (target {args.target:g}x): "
          f"{'met' if ok else 'NOT met'}")
    return 0 if ok else 1
