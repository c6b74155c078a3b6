"""``vbcs lab``: the lab emulator's command line (options, key, envelope, listen checks).

Called by :mod:`vbcs_mb.cli.hybrid`: ``add_arguments(p)`` defines the
options, ``run(args, site_for)`` runs the lab, ``site_for(scenario)`` being the virtual lab a scenario
describes. The lab's limits come from the command line (``--stroke-limit`` ...), else the scenario's
``[lab]`` section, whose "auto" means the ``[hybrid]`` interlock of the same name.
"""

from __future__ import annotations

import signal
import sys
import threading

from ...errors import VbcsError
from ..config import LabConfig
from .limits import Envelope

LIMITS = {"stroke_limit": "M", "velocity_limit": "M/S", "acceleration_limit": "M/S2", "force_limit": "N",
          "hold_timeout": "S"}


def add_arguments(p) -> None:
    p.add_argument("scenario", nargs="?", help="scenario TOML file: the virtual lab, and its [lab] limits")
    p.add_argument("--listen", metavar="udp://HOST:PORT",
                   help="where to listen, e.g. udp://127.0.0.1:9100 (an address off loopback needs --key)")
    p.add_argument("--key", metavar="FILE", help="the link's key file (default: the scenario's hybrid.key_file)")
    p.add_argument("--make-key", metavar="FILE", help="write a new random key to FILE (mode 0600) and exit")
    for name, unit in LIMITS.items():
        p.add_argument("--" + name.replace("_", "-"), metavar=unit, default=None, help=f"sets lab.{name}")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scenario key (repeatable)")


def overrides(args) -> list:
    """``--set`` items, plus one ``lab.KEY=VALUE`` per limit option given (checked like any scenario key)."""
    return list(args.overrides) + [f"lab.{name}={getattr(args, name)}" for name in LIMITS
                                   if getattr(args, name) is not None]


def envelope_from(scenario) -> Envelope:
    """The lab's own limits: ``[lab]``, "auto" taking the ``[hybrid]`` interlock of the same name."""
    lab = LabConfig.from_scenario(scenario)
    return Envelope(stroke=lab.stroke_limit, velocity=lab.velocity_limit, acceleration=lab.acceleration_limit,
                    force=lab.force_limit)


def options_from_args(args, scenario) -> dict:
    """:class:`~vbcs_mb.hybrid.link.labserver.LabServer` keywords: key, envelope, hold and ramp times."""
    from .auth import link_key

    lab = LabConfig.from_scenario(scenario)
    return dict(key=link_key(args.key, scenario), envelope=envelope_from(scenario), hold_timeout=lab.hold_timeout,
                ramp_time=lab.ramp_time)


def run(args, site_for) -> int:
    from ...scenario.loader import load
    from .auth import make_key_file
    from .labserver import check_listen, run_lab

    if args.make_key:
        key = make_key_file(args.make_key)
        print(f"wrote a new key to {args.make_key} (key id {key.id:#010x}, mode 0600); give the client host a copy "
              f"over a secure channel (e.g. scp)")
        return 0
    if not args.scenario or not args.listen:
        raise VbcsError("vbcs lab needs a scenario and --listen udp://HOST:PORT (or --make-key FILE)")
    scenario = load(args.scenario, overrides(args))
    options = options_from_args(args, scenario)
    check_listen(args.listen, options["key"])
    if not options["key"].keyed:
        print(f"vbcs: warning: {args.listen}: the lab link is not authenticated (no --key, no hybrid.key_file): "
              f"anyone on this host can drive the lab", file=sys.stderr, flush=True)
    stop, caught = threading.Event(), []

    def on_signal(signum, frame):  # Ctrl-C or SIGTERM: stop serving; the open session is ramped to rest
        caught.append(signal.Signals(signum).name)
        stop.set()
        if len(caught) == 2:
            print("vbcs: ramping the lab's actuators to rest; Ctrl-C or SIGTERM again forces exit (they then hold "
                  "their last set-point)", file=sys.stderr, flush=True)

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        out = run_lab(args.listen, lambda: site_for(scenario), stop, log=lambda msg: print(msg, flush=True),
                      should_abort=lambda: len(caught) >= 3, **options)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    if out["unsafe"]:  # never "at rest" unless every ramp to rest completed
        why = "; ".join(out["unsafe"])
        raise VbcsError(f"the lab stopped{f' ({caught[0]})' if caught else ''} but its actuators are NOT at rest: "
                        f"{why}")
    if caught:
        print(f"vbcs: interrupted ({caught[0]}); the lab's actuators are at rest", file=sys.stderr)
        return 130
    return 0
