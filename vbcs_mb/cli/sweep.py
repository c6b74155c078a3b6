"""``vbcs sweep``: the subcommand (registered through ``vbcs_mb.cli.PLUGINS``)."""

from __future__ import annotations

import argparse
import os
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
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--param", action="append", default=[], metavar="KEY",
                   help="swept scenario key, section.key (repeatable; each with its own --values)")
    p.add_argument("--values", action="append", default=[], metavar="LIST",
                   help="values of the matching --param: v1,v2,... or start:stop:step")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="roughness realisations per point: roughness.seed = 0..N-1 (default: the scenario's seed)")
    p.add_argument("--engine", default="handcoded", help="handcoded (default) or exudyn")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key for every run (repeatable)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: os.cpu_count(); 0 = run in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on a Dask distributed cluster instead, e.g. tcp://HOST:8786 (the workers need this "
                        "package installed, no shared files: the scenario and its files travel with the tasks, "
                        "the results come back here)")
    p.add_argument("--out", default=None, help="output directory (default: results/<scenario name>-sweep)")
    p.add_argument("--no-timeseries", action="store_true",
                   help="delete each run's timeseries.csv once its summary is written (saves disk)")
    p.add_argument("--no-plots", action="store_true", help="do not draw daf.png and deck_acceleration.png")
    p.add_argument("--fast", action="store_true",
                   help="moving-force vehicles only: solve every run as exact modal oscillators in this process "
                        "(seconds for hundreds of runs; sweep.csv only, no runs/ folders; see docs/sweeps.md)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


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
    from ..sweep.core import plan, run_sweep
    from ..sweep.plots import plot

    if args.workers is not None and args.workers < 0:
        raise SweepError(f"--workers: expected a whole number >= 0, got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise SweepError("--workers is for the local process pool; with --scheduler the cluster's workers run")
    axes = axes_from_args(args.param, args.values)
    out = Path(args.out) if args.out else Path("results") / (Path(args.scenario).stem + "-sweep")
    if args.fast:
        return fast_handler(args, axes, out)
    pl = plan(args.scenario, axes, args.seeds, args.overrides, args.engine, out, args.no_timeseries)
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    where = f"Dask cluster {args.scheduler}" if args.scheduler else (
        "this process" if workers == 0 else f"{workers} local worker process{'es' if workers != 1 else ''}")
    if not args.quiet:
        print(f"sweep: {len(pl.points)} runs of {args.scenario} on {where}; results in {out}/", file=sys.stderr)
    res = run_sweep(pl, workers=workers, scheduler=args.scheduler, progress=not args.quiet)
    if not args.no_plots and not res.interrupted:
        res.plots = plot(out)
    return _report(res, pl, out)


def _report(res, pl, out, tracebacks=True) -> int:
    for note in res.notes:
        print(f"vbcs: {note}", file=sys.stderr)
    line = (f"{len(pl.points)} runs: {res.executed} run now, {res.skipped} already finished, {res.failed} failed; "
            f"{res.wall_time:.1f} s; table {res.csv}")
    if res.plots:
        line += "; plots " + ", ".join(str(p) for p in res.plots)
    print(line)
    if res.interrupted:
        print(f"sweep interrupted: run the same command again to finish the remaining "
              f"{len(pl.points) - len(res.rows)} runs", file=sys.stderr)
        return 130
    if res.failed:
        first = next(r for r in res.rows.values() if r["status"] == "failed")
        where = f" (traceback in {out / 'runs' / first['id'] / 'error.txt'})" if tracebacks else ""
        print(f"{res.failed} run(s) failed, e.g. {first['id']}: {first['error']}{where}", file=sys.stderr)
        return 1
    return 0


def fast_handler(args, axes, out) -> int:
    from ..sweep.core import plan
    from ..sweep.fast import ENGINE, run_fast
    from ..sweep.plots import plot
    from ..threads import pin

    if args.engine != "handcoded":
        raise SweepError(f"--fast solves the runs itself (exact modal superposition); drop --engine {args.engine}")
    if args.scheduler is not None or args.workers is not None:
        raise SweepError("--fast runs in this process: drop --workers / --scheduler")
    pin()
    pl = plan(args.scenario, axes, args.seeds, args.overrides, ENGINE, out, keep=True)
    if not args.quiet:
        print(f"sweep: {len(pl.points)} runs of {args.scenario}, fast path; results in {out}/", file=sys.stderr)
    res = run_fast(pl, progress=not args.quiet)
    if not args.no_plots and not res.interrupted:
        res.plots = plot(out)
    return _report(res, pl, out, tracebacks=False)


def main(argv=None) -> int:
    """``python -m vbcs_mb.sweep``: the same as ``vbcs sweep``, plus ``--bench`` and ``--plot DIR``."""
    from .common import guarded

    return guarded(_main, list(sys.argv[1:] if argv is None else argv))


def _main(argv) -> int:
    if argv and argv[0] == "--bench":
        from ..sweep.speedup import main as bench_main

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
