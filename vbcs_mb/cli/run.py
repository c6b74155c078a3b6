"""``vbcs run``, ``vbcs crosscheck`` and ``vbcs keys``."""

from __future__ import annotations

import sys

from .common import common, out_dir, say, timing_line


def register(sub) -> None:
    from ..estimate import add_arguments  # --allow-large (the estimate module is light: no numpy)
    from ..record.live import add_arguments as live_arguments  # stdlib only: keeps --help fast

    p = sub.add_parser("run", help="simulate a crossing; writes timeseries.csv and summary.json")
    common(p, "<engine>")
    add_arguments(p)
    live_arguments(p)
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("crosscheck", help="run both engines on a scenario and compare them")
    common(p, "crosscheck", engine=False)
    add_arguments(p)
    p.set_defaults(func=cmd_crosscheck)
    p = sub.add_parser("keys", help="print the table of scenario keys (or, with MODEL, of one vehicle model's keys)")
    p.add_argument("model", nargs="?", default=None,
                   help="a vehicle model: a script in ./models (or the scenario's models/) or a preset")
    p.add_argument("--scenario", default=None, help="with MODEL: also look in this scenario's models/ folders")
    p.set_defaults(func=cmd_keys)


def cmd_run(args) -> int:
    from .. import api
    from ..record.live import options_from_args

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
    if s["status"] == "interrupted":
        line += f"; INTERRUPTED by {s['reason']} (data kept)"
    print(line)
    for w in s.get("warnings") or []:  # one line each (the verification's notices, the contact's warnings)
        print(f"vbcs: warning: {w}", file=sys.stderr)
    v = s.get("verification") or {}
    if v.get("status") == "verified":
        g = v["governing"]
        print(f"verified: estimated error <= {g['error']:.2g} % on every channel (largest: {g['channel']}; "
              f"run.tolerance {v['tolerance']:g} %), reported run at dt = {v['dt_reported']:g} s, "
              f"{v['runs']} runs")
    print(f"results in {out}/ (timeseries.csv, summary.json)")
    return 0 if s["status"] == "complete" else 130


def cmd_crosscheck(args) -> int:
    from .. import api

    out = out_dir(args, "crosscheck")
    check = api.crosscheck(api.load(args.scenario, args.overrides), out=out, rerun=args.rerun,
                           allow_large=args.allow_large, log=print)
    rows, failed = check.rows, check.failed
    print(f"crosscheck {args.scenario}: {len(rows) - len(failed)}/{len(rows)} channels within tolerance; "
          f"report {out}/report.md")
    for r in failed[:10]:
        print(f"  {r['channel']}: RMSD {r['rmsd']:.2%} > {r['tolerance']:.0%}")
    if check.hint:
        print(f"  {check.hint.replace('`', '')}")
    return 1 if failed else 0


def cmd_keys(args) -> int:
    from ..scenario.schema import docs, model_keys
    from ..vehicle.presets import PRESETS

    if args.model:
        print(model_keys(args.model, args.scenario))
        return 0
    print(docs({f"vehicle: model = \"{name}\"": table for name, (table, _) in PRESETS.items()}))
    return 0
