"""``vbcs bench``."""

from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("bench", help="how fast: whole commands against the import floor, the first run, stepping, Exudyn, a sweep")
    add_arguments(p)
    p.set_defaults(func=cmd_bench)


def add_arguments(p) -> None:
    p.add_argument("--engine", action="append", default=None, help="engine(s) to time (default: every registered one)")
    p.add_argument("--cases", default="case1,case2", help="comma-separated scenario names in scenarios/")
    p.add_argument("--repeat", type=int, default=3, help="repetitions of each stepping figure (best and median)")
    p.add_argument("--command-repeat", type=int, default=5, help="repetitions of each whole command")
    p.add_argument("--scenarios", default=None, help="folder of the scenarios (default: ./scenarios)")
    p.add_argument("--hybrid", action="store_true", help="also time the hybrid loop in --realtime (latency, overruns)")
    p.add_argument("--no-table", dest="table", action="store_false",
                   help="only the per-case stepping table (skip whole commands, the sweep and the summary table)")
    p.add_argument("--no-first-run", dest="first_run", action="store_false",
                   help="skip the first-run figure (a run on an empty numba cache: every kernel compiles, ~10-20 s)")
    p.add_argument("--workers", type=int, default=2, help="worker processes of the sweep figure (0: skip it)")
    p.add_argument("--sweep-speeds", default="100:300:20", metavar="LIST", help="km/h of the sweep figure")
    p.add_argument("--sweep-trains", default=",".join(f"A{i}" for i in range(1, 11)), metavar="LIST",
                   help="HSLM trains of the sweep figure")


def cmd_bench(args) -> int:
    from .. import api

    api.bench(engines=args.engine, cases=args.cases, repeat=args.repeat, command_repeat=args.command_repeat,
              scenarios=args.scenarios, hybrid=args.hybrid, table=args.table, first_run=args.first_run,
              workers=args.workers, sweep_speeds=args.sweep_speeds, sweep_trains=args.sweep_trains)
    return 0  # a benchmark: it prints its numbers and never fails on them
