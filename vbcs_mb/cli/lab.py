"""``vbcs lab``: the lab-side emulator (the work: :func:`vbcs_mb.api.serve_lab`, :func:`vbcs_mb.api.make_key`)."""

from __future__ import annotations

import sys

# the lab's limit options, lab.<name> with their units (vbcs_mb.hybrid.link.labrun.LIMITS; standard library here)
LIMITS = {"stroke_limit": "M", "velocity_limit": "M/S", "acceleration_limit": "M/S2", "force_limit": "N",
          "hold_timeout": "S"}


def register(sub) -> None:
    from .common import set_argument

    p = sub.add_parser("lab", help="the lab-side emulator: actuator model + specimen behind a network site")
    p.add_argument("scenario", nargs="?", help="scenario TOML file: the virtual lab, and its [lab] limits")
    p.add_argument("--listen", metavar="udp://HOST:PORT",
                   help="where to listen, e.g. udp://127.0.0.1:9100 (an address off loopback needs --key)")
    p.add_argument("--key", metavar="FILE", help="the link's key file (default: the scenario's hybrid.key_file)")
    p.add_argument("--make-key", metavar="FILE", help="write a new random key to FILE (mode 0600) and exit")
    for name, unit in LIMITS.items():
        p.add_argument("--" + name.replace("_", "-"), metavar=unit, default=None, help=f"sets lab.{name}")
    set_argument(p)
    p.set_defaults(func=cmd_lab)


def cmd_lab(args) -> int:
    from .. import api
    from ..errors import VbcsError

    if args.make_key:
        key = api.make_key(args.make_key)
        print(f"wrote a new key to {args.make_key} (key id {key.id:#010x}, mode 0600); give the client host a copy "
              f"over a secure channel (e.g. scp)")
        return 0
    if not args.scenario or not args.listen:
        raise VbcsError("vbcs lab needs a scenario and --listen udp://HOST:PORT (or --make-key FILE)")
    caught = api.serve_lab(args.scenario, args.listen, args.key, args.overrides,
                           {name: getattr(args, name) for name in LIMITS},
                           log=lambda line: print(line, flush=True),
                           alert=lambda line: print(f"vbcs: {line}", file=sys.stderr, flush=True))
    if caught:
        print(f"vbcs: interrupted ({caught}); the lab's actuators are at rest", file=sys.stderr)
        return 130
    return 0
