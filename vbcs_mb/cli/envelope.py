"""``vbcs envelope``: the EN 1991-2 high-speed check (the work: :mod:`vbcs_mb.sweep.envelope`)."""

from __future__ import annotations

import argparse
import sys
import time

from ..sweep.envelope import SPEED, SPEEDS, TRAINS
from .common import study_arguments, study_out

DESCRIPTION = """\
The EN 1991-2 high-speed check of the scenario's bridge: every HSLM-A train (EN 1991-2
Annex E) at every speed, each crossing solved exactly as modal oscillators under the
moving axle forces (seconds for the 650 crossings of the default grid). Writes OUT/sweep.csv
(every train and speed), OUT/envelope.csv (the maximum over the trains per speed, with the
train) and OUT/envelope.png (with the EN 1990 A2 deck-acceleration limits, 3.5 m/s^2
ballasted, 5 m/s^2 direct-fastened). The scenario's vehicle must be vehicle.model = "hslm"."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file with vehicle.model = \"hslm\" (e.g. scenarios/hslm_a1.toml)")
    p.add_argument("--trains", default=TRAINS, metavar="LIST", help=f"HSLM-A trains (default {TRAINS})")
    p.add_argument("--speeds", default=SPEEDS, metavar="LIST",
                   help=f"speeds in km/h, v1,v2,... or start:stop:step (default {SPEEDS})")
    study_arguments(p, "envelope", "envelope.png", "bridge.damping_ratio=0.02")
    p.add_argument("--design-speed", type=float, default=None, metavar="KMH",
                   help="the line's maximum speed: envelope.png marks 1.2 x it (default: the top of --speeds / 1.2)")


def register(subparsers) -> None:
    p = subparsers.add_parser("envelope", help="EN 1991-2 check: HSLM-A1..A10 over a speed range, in seconds",
                              description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    p.set_defaults(func=handler)


def handler(args) -> int:
    t0 = time.perf_counter()
    out = study_out(args, "envelope")
    from ..api import envelope
    from ..sweep.envelope import limits
    from ..sweep.grid import parse_values

    res = envelope(args.scenario, parse_values(args.trains), parse_values(args.speeds), args.overrides, out,
                   progress=not args.quiet, plots=not args.no_plots, design_speed=args.design_speed)
    env = res.envelope
    for note in res.notes:  # e.g. the folder held another sweep, whose table this one replaces
        print(f"vbcs: {note}", file=sys.stderr)
    line = f"envelope: {len(res.plan.points)} crossings in {time.perf_counter() - t0:.1f} s"
    if env:
        top = max(env, key=lambda r: r["max_deck_acceleration_30hz"])
        daf = max(env, key=lambda r: r["daf"])
        over = {lim: sum(r["max_deck_acceleration_30hz"] > lim for r in env) for lim, _ in limits()}
        line += (f"; max deck acceleration {top['max_deck_acceleration_30hz']:.2f} m/s^2 "
                 f"({top['max_deck_acceleration_30hz_train']} at {top[SPEED]:g} km/h), above 3.5 m/s^2 at "
                 f"{over[3.5]} and above 5 m/s^2 at {over[5.0]} of {len(env)} speeds; max DAF {daf['daf']:.3f} "
                 f"({daf['daf_train']} at {daf[SPEED]:g} km/h)")
    print(line)
    print(f"results in {out}/ (" + ", ".join(["sweep.csv", "envelope.csv"] + [p.name for p in res.plots]) + ")")
    if res.interrupted:
        print("envelope interrupted: sweep.csv holds the crossings done", file=sys.stderr)
        return 130
    if res.failed:
        first = next(r for r in res.rows.values() if r["status"] == "failed")
        print(f"{res.failed} crossing(s) failed, e.g. {first['id']}: {first['error']}", file=sys.stderr)
        return 1
    return 0
