"""``vbcs view``: open a recording (the work: :mod:`vbcs_mb.view`)."""

from __future__ import annotations


def register(subparsers) -> None:
    """Add ``vbcs view FILE.rrd``."""
    p = subparsers.add_parser("view", help="open a .rrd recording (native viewer, or the web viewer when headless)")
    p.add_argument("file", help="recording (.rrd), e.g. from vbcs run --rerun FILE.rrd")
    p.add_argument("--web", action="store_true", default=None, help="serve the web viewer even if a display exists")
    p.add_argument("--web-port", type=int, default=9090, help="HTTP port of the web viewer (default 9090)")
    p.add_argument("--grpc-port", type=int, default=9876, help="gRPC port the web viewer reads from (default 9876)")
    p.add_argument("--open-browser", dest="open_browser", action="store_true", default=None,
                   help="open a browser on the web viewer (default: only with a display)")
    p.add_argument("--no-browser", dest="open_browser", action="store_false", help="never open a browser")
    p.set_defaults(func=handler)


def handler(a) -> int:
    from .. import api

    return api.view(a.file, a.web, a.web_port, a.grpc_port, a.open_browser)
