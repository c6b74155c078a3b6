"""``vbcs vrths``: the RTHS benchmark's Table 3 through our hybrid layer (:func:`vbcs_mb.api.vrths`)."""

from __future__ import annotations

from pathlib import Path

from .common import say


def register(sub) -> None:
    p = sub.add_parser("vrths", help="the RTHS benchmark (Silva et al. 2020): its frame, controller and plant "
                                     "through the hybrid layer, against its Table 3")
    p.add_argument("--out", default="results/vrths", help="where vrths.json, vrths.md and summary.json go "
                                                           "(default: results/vrths)")
    p.add_argument("--cases", default="1,2,3,4", help="building cases, comma-separated (default: 1,2,3,4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise, drawn by the benchmark's own generator (default 0: "
                                                          "the realisation of its Table 3)")
    p.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="N realisations of the sensor noise per case (seeds S .. S+N-1), each J their mean (default 1)")
    p.add_argument("--perturb", type=int, nargs="?", const=20, default=None, metavar="N",
                   help="also N perturbed plants per case, the benchmark's normal draws (default 20)")
    p.add_argument("--perturb-seed", type=int, default=0, metavar="S", help="seed of the draws (default 0)")
    p.set_defaults(func=cmd_vrths)


def cases(text: str) -> tuple:
    from ..errors import VbcsError

    try:
        out = tuple(int(c) for c in text.split(","))
    except ValueError:
        out = ()
    if not out or any(c not in (1, 2, 3, 4) for c in out):
        raise VbcsError(f"--cases: expected building cases among 1,2,3,4 separated by commas, got {text!r}")
    return out


def cmd_vrths(args) -> int:
    from .. import api
    from ..errors import VbcsError

    if args.seed < 0:
        raise VbcsError(f"--seed: expected a whole number >= 0, got {args.seed}")
    r = api.vrths(Path(args.out), cases(args.cases), args.seed, args.perturb, args.perturb_seed, progress=say,
                  seeds=args.seeds)
    print(r["markdown"], end="")
    if "perturbed" in r:
        print(f"perturbed plants: {args.perturb} draws per case in {args.out}/vrths-perturbed.json")
    print(f"results in {args.out}/ (vrths.json, vrths.md, summary.json) in {r['seconds']:.0f} s")
    return 0
