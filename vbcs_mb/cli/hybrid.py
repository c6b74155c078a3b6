"""``vbcs hybrid``, ``vbcs identify`` and ``vbcs tables``."""

from __future__ import annotations

import sys
from pathlib import Path

from ..hybrid.names import COMPENSATIONS
from .common import common, out_dir, say, timing_line


def register(sub) -> None:
    p = sub.add_parser("hybrid", help="a substructured hybrid test: one carriage in the (virtual or remote) lab")
    common(p, "hybrid-<compensation>")
    p.add_argument("--compensation", default=None,
                   help=" | ".join(COMPENSATIONS) + " (default: scenario)")
    p.add_argument("--site", default=None, help="local | udp://HOST:PORT (default: scenario)")
    p.add_argument("--realtime", action="store_true", help="pace the loop to the wall clock at dt")
    p.add_argument("--no-reference", action="store_true", help="skip the fully numerical reference run")
    p.add_argument("--key", metavar="FILE", help="the lab link's key file (default: the scenario's hybrid.key_file)")
    from .common import resource_arguments
    from .live import add_arguments as live_arguments

    perturb_arguments(p)
    resource_arguments(p)
    live_arguments(p)
    p.set_defaults(func=cmd_hybrid)

    p = sub.add_parser("identify", help="identify the loaded plant on the test's site (multisine through the "
                                        "gate); writes OUT/plant.json for hybrid.plant_file")
    common(p, "identify", engine=False)
    p.add_argument("--site", default=None, help="local | udp://HOST:PORT (default: scenario)")
    p.add_argument("--key", metavar="FILE", help="the lab link's key file (default: the scenario's hybrid.key_file)")
    p.add_argument("--realtime", action="store_true", help="pace the excitation to the wall clock at dt")
    p.set_defaults(func=cmd_identify)

    p = sub.add_parser("tables", help="the paper's Tables 5 and 6 for our hybrid tests, every compensator")
    p.add_argument("--scenarios", default="scenarios", help="folder with case1.toml and case2.toml")
    p.add_argument("--out", default="results/tables", help="where the runs go (default: results/tables)")
    p.add_argument("--engine", default="handcoded", help="handcoded (default) or exudyn: the engine of every test")
    p.add_argument("--csi", action="store_true", help="instead: every compensator under Eq. 15 and under the "
                   "servo-hydraulic actuator (CSI), nominal and perturbed")
    p.add_argument("--draws", type=int, default=20, help="--csi: perturbed draws per compensator (default 20, the "
                                                         "RTHS benchmark's least)")
    p.add_argument("--workers", type=int, default=None, help="--csi: worker processes (default: os.cpu_count())")
    p.set_defaults(func=cmd_tables)


DEFAULT_DRAWS = 20  # vbcs_mb.studies.perturb.DEFAULT_DRAWS: the benchmark's least (tests/test_cli_table.py)


def perturb_arguments(p) -> None:
    """``--perturb N`` and its options."""
    p.add_argument("--perturb", type=int, nargs="?", const=DEFAULT_DRAWS, default=None, metavar="N",
                   help=f"robustness: repeat the test over N draws (default {DEFAULT_DRAWS}, the benchmark's least) of "
                        "the scenario's [perturb] ranges (uniform or normal) and report each criterion's spread "
                        "(OUT/sweep.csv, OUT/perturb.json)")
    p.add_argument("--perturb-seed", type=int, default=0, metavar="S", help="seed of the draws (default 0)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="--perturb: local worker processes (default: os.cpu_count(); 0 = this process)")


def hybrid_out(args, scenario) -> Path:
    comp = args.compensation or scenario["hybrid.compensation"]
    kind = f"hybrid-{comp}" + ("" if args.engine == "handcoded" else f"-{args.engine}")
    return out_dir(args, kind)


def cmd_hybrid(args) -> int:
    from .. import api

    scenario = api.load(args.scenario, args.overrides)
    out = hybrid_out(args, scenario)
    if args.perturb is not None:
        return cmd_perturbed(args, perturb_out(args, out))
    from ..errors import HybridStopped
    from .live import options_from_args

    live = options_from_args(args)
    try:
        r = api.hybrid(scenario, args.engine, args.site, args.compensation, args.realtime, not args.no_reference,
                       out, args.rerun, args.key, allow_large=args.allow_large, log=say, live=live)
    except HybridStopped as e:  # stopped by a signal: exit 130, as `vbcs run`; any other stop: exit 2
        if e.result.summary.get("reason") not in ("SIGINT", "SIGTERM"):
            raise
        print(f"vbcs: interrupted: {' '.join(str(e).split())}", file=sys.stderr)
        return 130
    s = r.summary
    m = s["hybrid"].get("actuator", {}).get("fastest_mode", {})
    if (m.get("growth_per_s") or 0) > 0:
        print(f"vbcs: warning: the virtual lab's inner loop is unstable with this specimen (CSI): a {m['hz']:.3g} Hz "
              f"mode grows at {m['growth_per_s']:.3g} 1/s", file=sys.stderr)
    line = f"hybrid ({s['hybrid']['compensation']}): {timing_line(s)}"
    m = (s.get("metrics") or {}).get("span1.mid.disp")
    if m and m.get("rmsd") is not None:
        line += f"; span1 midspan vs reference: PVE {m['pve']:.2%}, RMSD {m['rmsd']:.2%}, CC {m['cc']:.5f}"
    print(line)
    print(f"results in {out}/ (timeseries.csv, summary.json, commands.csv)")
    return 0


def perturb_out(args, out: Path) -> Path:
    """--out as given, else the hybrid test's default folder with ``-perturb``."""
    return Path(args.out) if args.out else out.with_name(out.name + "-perturb")


def cmd_perturbed(args, out) -> int:
    """``vbcs hybrid SCENARIO --perturb N``: the runs (:func:`vbcs_mb.api.perturbed`), then the spread table."""
    from .. import api
    from ..errors import VbcsError
    from ..studies.perturb import spread_table

    for flag, given in (("--site", args.site not in (None, "local")), ("--realtime", args.realtime),
                        ("--rerun", args.rerun), ("--no-reference", args.no_reference)):
        if given:
            raise VbcsError(f"--perturb runs the virtual lab with its reference; it does not take {flag}")
    sets = list(args.overrides) + ([f'hybrid.compensation="{args.compensation}"'] if args.compensation else [])
    r = api.perturbed(args.scenario, args.perturb, args.perturb_seed, sets, args.engine, out, args.workers,
                      progress=True)
    print(f"{r['completed']} of {r['draws']} perturbed runs completed (seed {r['seed']}); spread of the criteria "
          f"(J in %, J1 in ms):")
    print(spread_table(r))
    print(f"results in {out}/ (sweep.csv, perturb.json, runs/)")
    if r["failed"]:
        f = r["failed"][0]
        print(f"{len(r['failed'])} run(s) failed or stopped, e.g. draw {f['draw']}: {f['error']}", file=sys.stderr)
    return 130 if r["interrupted"] else (1 if r["failed"] else 0)


def cmd_identify(args) -> int:
    from .. import api

    scenario = api.load(args.scenario, args.overrides)
    out = out_dir(args, "identify")
    plant = api.identify(scenario, args.site, out, args.key, args.realtime, log=say)
    modes = ", ".join(f"{m['hz']:.2f} Hz ({m['damping']:.1%})" for m in plant.modes if 0 < m["hz"] <= 100)
    print(f"identified: order {plant.order}, fit {plant.fit['nrmse']:.2%} (displacement {plant.fit['nrmse_disp']:.2%}, "
          f"force {plant.fit['nrmse_force']:.2%}); modes {modes or 'none below 100 Hz'}")
    print(f"results in {out}/ (plant.json, commands.csv); use it with --set hybrid.plant_file=\"{out}/plant.json\"")
    return 0


def cmd_tables(args) -> int:
    from .. import api

    print(api.tables(args.scenarios, args.out, engine=args.engine, log=say, csi=args.csi, draws=args.draws,
                     workers=args.workers))
    return 0
