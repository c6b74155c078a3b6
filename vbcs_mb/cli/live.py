"""``--rerun-live`` and its options, for ``vbcs run`` and ``vbcs hybrid`` (the view: :mod:`vbcs_mb.record.live`;
standard library only, so ``--help`` stays fast)."""

from __future__ import annotations

import argparse

from ..record.hold import HOLD
from ..record.live import DEFAULT_ADDRESS, DEFAULT_WEB_PORT, LiveOptions


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``--rerun-live [HOST:PORT]`` and ``--rerun-live-web-port`` ."""
    p.add_argument("--rerun-live", nargs="?", const=DEFAULT_ADDRESS, default=None, metavar="HOST:PORT",
                   help=f"watch the test live: serve it to rerun's web viewer (gRPC on HOST:PORT, default "
                        f"{DEFAULT_ADDRESS}) and print the address")
    p.add_argument("--rerun-live-web-port", type=int, default=DEFAULT_WEB_PORT, metavar="PORT",
                   help=f"HTTP port of the live web viewer (default {DEFAULT_WEB_PORT}); the test's history for "
                        "viewers that join late is served on the next port")
    p.add_argument("--rerun-live-hold", type=float, default=None, metavar="SECONDS",
                   help=f"how long the live view stays up after the test (default: until Enter or Ctrl-C on a "
                        f"terminal, else {HOLD:g} s; 0: close at once)")


def options_from_args(args) -> LiveOptions | None:
    """The LiveOptions of parsed arguments, or None without ``--rerun-live``; bad input raises VbcsError."""
    spec = getattr(args, "rerun_live", None)
    if spec is None:
        return None
    from ..errors import VbcsError

    host, _, port = spec.rpartition(":")
    try:
        port = int(port)
    except ValueError:
        raise VbcsError(f"--rerun-live: expected HOST:PORT (e.g. {DEFAULT_ADDRESS}), got {spec!r}") from None
    web = args.rerun_live_web_port
    if not 0 < port < 65536 or not 0 < web < 65535 or port in (web, web + 1):
        raise VbcsError(f"--rerun-live: expected two different ports in 1..65535, the gRPC port not the web port "
                        f"+ 1 (the history's), got {port} and {web}")
    hold = getattr(args, "rerun_live_hold", None)
    if hold is not None and not hold >= 0:
        raise VbcsError(f"--rerun-live-hold: expected seconds >= 0, got {hold:g}")
    return LiveOptions(host or "127.0.0.1", port, web, hold=hold)
