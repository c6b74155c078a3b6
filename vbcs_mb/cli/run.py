"""``vbcs run``, ``vbcs crosscheck`` and ``vbcs keys``."""

from __future__ import annotations

import sys

from .common import common, fewer_collections, out_dir, say, set_argument, timing_line


def register(sub) -> None:
    from .common import resource_arguments as add_arguments
    from .live import add_arguments as live_arguments

    p = sub.add_parser("run", help="simulate a crossing; writes timeseries.csv and summary.json")
    common(p, "<engine>")
    add_arguments(p)
    live_arguments(p)
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("crosscheck", help="run both engines on a scenario and compare them")
    common(p, "crosscheck", engine=False)
    add_arguments(p)
    p.set_defaults(func=cmd_crosscheck)
    p = sub.add_parser("check", help="check a scenario without running it: its values, set-up, resources and step")
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--engine", default="handcoded", help="handcoded (default) or exudyn")
    set_argument(p)
    add_arguments(p)
    p.set_defaults(func=cmd_check)
    p = sub.add_parser("keys", help="print the table of scenario keys (or, with MODEL, of one vehicle model's keys)")
    p.add_argument("model", nargs="?", default=None,
                   help="a vehicle model: a script in ./models (or the scenario's models/) or a preset")
    p.add_argument("--scenario", default=None, help="with MODEL: also look in this scenario's models/ folders")
    p.set_defaults(func=cmd_keys)


#: what ``vbcs run`` imports (the numerical stack with them), before it runs: :func:`~.common.fewer_collections`
RUN_IMPORTS = ("vbcs_mb.api", "vbcs_mb.compose", "vbcs_mb.run", "vbcs_mb.estimate", "vbcs_mb.record",
               "vbcs_mb.scenario.loader")
HANDCODED_IMPORTS = ("vbcs_mb.engines.handcoded", "vbcs_mb.analysis", "vbcs_mb.csvtext")


def cmd_run(args) -> int:
    # a one-shot command: the collector need not walk the numerical stack's objects
    with fewer_collections(RUN_IMPORTS + (HANDCODED_IMPORTS if args.engine == "handcoded" else ())):
        return _run(args)


def _run(args) -> int:
    from .. import api
    from ..wheels import lift_off_line
    from .live import options_from_args

    live = options_from_args(args)  # bad input: one line before anything runs
    out = out_dir(args, args.engine)
    r = api.run(api.load(args.scenario, args.overrides), args.engine, out=out, rerun=args.rerun,
                allow_large=args.allow_large, log=say, live=live)
    s = r.summary
    line = f"{s['engine']}: {timing_line(s)}"
    if s.get("peaks"):
        line += f"; span1 midspan peak {s['peaks']['span1.mid.disp'] * 1e3:.3f} mm"
        if s.get("daf") is not None:
            line += f", DAF {s['daf']:.3f}"
    line += lift_off_line(s)
    if s["status"] == "interrupted":
        line += f"; INTERRUPTED by {s['reason']} (data kept)"
    print(line)
    if s.get("stations"):
        print(station_line(s["stations"]))
    for w in s.get("warnings") or []:  # one line each (the verification's notices, the contact's warnings)
        print(f"vbcs: warning: {w}", file=sys.stderr)
    v = s.get("verification") or {}
    if v.get("status") == "verified":
        g = v["governing"]
        advisory = [f"{k} {'not finite' if c['error'] is None else format(c['error'], '.2g') + ' %'}"
                    for k, c in v["channels"].items() if c.get("advisory")]  # estimated, not judged
        print(f"verified: estimated error <= {g['error']:.2g} % on every channel it judges (largest: {g['channel']}; "
              f"run.tolerance {v['tolerance']:g} %), reported run at dt = {v['dt_reported']:g} s, "
              f"{v['runs']} runs" + (f"; advisory, not judged: {', '.join(advisory)}" if advisory else ""))
    print(f"results in {out}/ (timeseries.csv, summary.json)")
    return 0 if s["status"] == "complete" else 130


def station_line(stations: dict) -> str:
    """One line of the summary's ``stations`` block: per station its extremes in kN m, kN, mm.

    >>> station_line({"span1@0.25": {"disp_min": -1.9e-3, "disp_max": 2e-4, "M_max": 2.687e5, "M_min": -4.5e4},
    ...               "support1": {"R_30hz_max": 5.64e4, "R_30hz_min": -8e3, "R_dead_load": 2.824e5}})
    'stations: span1@0.25 disp -1.900 mm, M 268.7 / -45.0 kN m; support1 R (30 Hz) 56.4 / -8.0 kN (+ 282.4 dead load)'
    """
    parts = []
    for name, d in stations.items():
        bits = []
        if "disp_min" in d:
            bits.append(f"disp {d['disp_min'] * 1e3:.3f} mm")
        if "R_30hz_max" in d:
            bits.append(f"R (30 Hz) {d['R_30hz_max'] / 1e3:.1f} / {d['R_30hz_min'] / 1e3:.1f} kN "
                        f"(+ {d['R_dead_load'] / 1e3:.1f} dead load)")
        if "M_max" in d:
            bits.append(f"M {d['M_max'] / 1e3:.1f} / {d['M_min'] / 1e3:.1f} kN m")
        parts.append(f"{name} {', '.join(bits)}")
    return "stations: " + "; ".join(parts)


def cmd_crosscheck(args) -> int:
    with fewer_collections():  # a one-shot command: the collector need not walk the numerical stack's objects
        return _crosscheck(args)


def _crosscheck(args) -> int:
    from .. import api

    out = out_dir(args, "crosscheck")
    check = api.crosscheck(api.load(args.scenario, args.overrides), out=out, rerun=args.rerun,
                           allow_large=args.allow_large, log=say)
    rows, failed = check.rows, check.failed
    print(f"crosscheck {args.scenario}: {len(rows) - len(failed)}/{len(rows)} channels within tolerance; "
          f"report {out}/report.md")
    for name, r in check.results.items():  # each engine's own notices (its verification's, its contact's)
        for w in r.warnings:
            print(f"vbcs: warning: {name}: {w}", file=sys.stderr)
    for r in failed[:10]:
        print(f"  {r['channel']}: RMSD {r['rmsd']:.2%} > {r['tolerance']:.0%}")
    if check.hint:
        print(f"  {check.hint.replace('`', '')}")
    return 1 if failed else 0


def cmd_check(args) -> int:
    with fewer_collections():  # a one-shot command: the collector need not walk the numerical stack's objects
        return _check(args)


def _check(args) -> int:
    from .. import api
    from ..estimate import size

    c = api.check(api.load(args.scenario, args.overrides), args.engine, allow_large=args.allow_large)
    verify = "verified by step halving" if c["verify"] != "off" else "not verified (run.verify = \"off\")"
    print(f"{args.scenario}: ok for {c['engine']}: dt {c['dt'] * 1e3:g} ms to t_end {c['t_end']:.4g} s "
          f"({c['steps']} steps, {c['channels']} channels, memory {size(c['memory_bytes'])}, timeseries.csv "
          f"{size(c['output_bytes'])}); {verify} to {c['tolerance']:g} %")
    return 0


def cmd_keys(args) -> int:
    from .. import api

    print(api.keys(args.model, args.scenario))
    return 0
