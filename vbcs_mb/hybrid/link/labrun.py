"""The lab emulator's run: its limits, key and listen checks, then serving until a signal.

:func:`serve` is what ``vbcs lab`` (and :func:`vbcs_mb.api.serve_lab`) runs, with plain values:
``site_for(scenario)`` is the virtual lab a scenario describes (the hybrid layer's
:func:`~vbcs_mb.hybrid.experiment.lab_site`, passed in: the link sits below the loop). The lab's
limits are the scenario's ``[lab]`` section (a ``lab.KEY=VALUE`` override sets one), whose "auto"
means the ``[hybrid]`` interlock of the same name.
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


def limit_overrides(limits: dict) -> list:
    """``lab.KEY=VALUE`` overrides of the lab's limits given as {key: value} (None: not given); a key outside
    :data:`LIMITS` is refused.

    >>> limit_overrides({"stroke_limit": 0.05, "force_limit": None})
    ['lab.stroke_limit=0.05']
    """
    unknown = sorted(set(limits) - set(LIMITS))
    if unknown:
        raise VbcsError(f"lab limits: unknown {', '.join(unknown)}; expected some of {', '.join(LIMITS)}")
    return [f"lab.{name}={value}" for name, value in limits.items() if value is not None]


def envelope_from(scenario) -> Envelope:
    """The lab's own limits: ``[lab]``, "auto" taking the ``[hybrid]`` interlock of the same name."""
    lab = LabConfig.from_scenario(scenario)
    return Envelope(stroke=lab.stroke_limit, velocity=lab.velocity_limit, acceleration=lab.acceleration_limit,
                    force=lab.force_limit)


def server_options(scenario, key_file=None) -> dict:
    """:class:`~vbcs_mb.hybrid.link.labserver.LabServer` keywords: key, envelope, hold and ramp times."""
    from .auth import link_key

    lab = LabConfig.from_scenario(scenario)
    return dict(key=link_key(key_file, scenario), envelope=envelope_from(scenario), hold_timeout=lab.hold_timeout,
                ramp_time=lab.ramp_time)


def _stderr(line: str) -> None:
    print(f"vbcs: {line}", file=sys.stderr, flush=True)


def serve(scenario, listen: str, site_for, key_file=None, log=print, alert=_stderr) -> str | None:
    """Serve ``scenario``'s virtual lab on ``listen`` (udp://HOST:PORT) until SIGINT or SIGTERM; returns the
    signal's name (None if the server ended by itself). ``log(line)`` gets the server's lines, ``alert(line)``
    the operator's warnings (an unauthenticated link, the second signal). A second signal ramps the open
    session's actuators to rest, a third forces exit; raises :class:`~vbcs_mb.errors.VbcsError` if the lab
    stopped with its actuators not at rest."""
    from .labserver import check_listen, run_lab

    options = server_options(scenario, key_file)
    check_listen(listen, options["key"])
    if not options["key"].keyed:
        alert(f"warning: {listen}: the lab link is not authenticated (no --key, no hybrid.key_file): anyone on "
              f"this host can drive the lab")
    stop, caught = threading.Event(), []

    def on_signal(signum, frame):  # Ctrl-C or SIGTERM: stop serving; the open session is ramped to rest
        caught.append(signal.Signals(signum).name)
        stop.set()
        if len(caught) == 2:
            alert("ramping the lab's actuators to rest; Ctrl-C or SIGTERM again forces exit (they then hold their "
                  "last set-point)")

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        out = run_lab(listen, lambda: site_for(scenario), stop, log=log,
                      should_abort=lambda: len(caught) >= 3, **options)
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    if out["unsafe"]:  # never "at rest" unless every ramp to rest completed
        why = "; ".join(out["unsafe"])
        raise VbcsError(f"the lab stopped{f' ({caught[0]})' if caught else ''} but its actuators are NOT at rest: "
                        f"{why}")
    return caught[0] if caught else None
