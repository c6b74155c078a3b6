"""What every command shares: the common arguments, the default output folder, and the rule
that a library error is one line on stderr and exit code 2."""

from __future__ import annotations

import argparse
import sys
import unicodedata
import warnings
from contextlib import contextmanager
from pathlib import Path

from ..errors import VbcsError

RESULTS = Path("results")


def resource_arguments(p) -> None:
    """``--allow-large`` for a command that runs a scenario (``vbcs run``, ``vbcs hybrid``, ``vbcs crosscheck``)."""
    p.add_argument("--allow-large", action="store_true",
                   help="allow a run above 2 GB of timeseries.csv or 10 min of set-up (same as "
                        "--set run.allow_large=true)")


def set_argument(p, every: str = "") -> None:
    """``--set SECTION.KEY=VALUE`` (repeatable) into ``args.overrides``; ``every``: e.g. " for every run"."""
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help=f"override a scenario key{every} (repeatable)")


def study_arguments(p, kind: str, plots: str, example: str = "") -> None:
    """What the many-run commands (``vbcs sweep``, ``vbcs envelope``) share: ``--set`` (for every run), ``--out``
    (default results/<scenario name>-<kind>), ``--no-plots`` (do not draw ``plots``) and ``--quiet`` (no progress
    bar)."""
    set_argument(p, " for every run" + (f", e.g. {example}" if example else ""))
    p.add_argument("--out", default=None, help=f"output directory (default: results/<scenario name>-{kind})")
    p.add_argument("--no-plots", action="store_true", help=f"do not draw {plots}")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def common(p: argparse.ArgumentParser, kind: str, engine: bool = True) -> None:
    """scenario, --engine, --set, --out (default: results/<scenario>-<kind>), --rerun."""
    p.add_argument("scenario", help="scenario TOML file")
    if engine:
        p.add_argument("--engine", default="handcoded", help="handcoded (default) or exudyn")
    set_argument(p)
    p.add_argument("--out", default=None, metavar="DIR",
                   help=f"output folder (default: results/<scenario name>-{kind}); an earlier vbcs result there is "
                        "replaced (with a notice), any other existing folder refused")
    p.add_argument("--rerun", metavar="FILE.rrd", default=None, help="also write a rerun recording (vbcs view FILE.rrd)")


QUIET = False  # --quiet: no progress lines (cli.main sets it)

#: the cyclic garbage collector's thresholds for a one-shot simulation command (``vbcs run``, ``crosscheck``,
#: ``check``): it imports the numerical stack (about a million objects, alive to the end) and allocates few
#: cycles; at Python's default (700, 10, 10) the collector walked those objects 165 times in a Case 2 run
#: (0.15-0.25 s of wall time at load 10, its one full collection 60-80 ms). Not for the paced hybrid loop: a
#: young generation of 20000 objects is a pause of its own.
GC_THRESHOLDS = (20_000, 20, 100)


@contextmanager
def fewer_collections(imports=()):
    """:data:`GC_THRESHOLDS` while the command runs (the caller's own thresholds after it: a test calling
    :func:`vbcs_mb.cli.main` in its process keeps its own).

    ``imports``: the modules the command will import (the numerical stack comes with them), imported first with
    the collector off, and what is alive then frozen (``gc.freeze``: never walked by a collection) until the
    command ends. Their million objects are alive to the end: a collection only walks them to find nothing (in
    a Case 2 run, four young-generation collections during the imports, 5-9 ms each, and a later one of ~7 ms:
    ~35 ms). What they leave as garbage cycles is kept until then. Nothing changes where the collector is off
    already or something else froze objects (a caller's own policy)."""
    import gc
    import importlib

    before, frozen = gc.get_threshold(), False
    gc.set_threshold(*GC_THRESHOLDS)
    try:
        if imports and gc.isenabled() and gc.get_freeze_count() == 0:
            gc.disable()
            try:
                for name in imports:
                    importlib.import_module(name)
            finally:
                gc.freeze()
                frozen = True
                gc.enable()
        yield
    finally:
        if frozen:
            gc.unfreeze()
        gc.set_threshold(*before)


def say(line: str) -> None:
    """A progress line on stdout, flushed (the live view's address must show before the run ends); none with
    --quiet."""
    if not QUIET:
        print(line, flush=True)


def study_out(args, kind: str) -> Path:
    """A many-run command's --out, or results/<scenario stem>-<kind>."""
    return Path(args.out) if args.out else RESULTS / (Path(args.scenario).stem + f"-{kind}")


def out_dir(args, kind: str) -> Path:
    """--out, or results/<scenario stem>-<kind> (the library checks it, and says when it replaced an earlier
    result: vbcs_mb.resultfolder)."""
    return Path(args.out) if args.out else RESULTS / f"{Path(args.scenario).stem}-{kind}"


def guarded(command, *args) -> int:
    """Run a command; a VbcsError becomes one line on stderr and exit 2, Ctrl-C exit 130. Warnings
    of the toolkit (VbcsWarning) are printed once each (each distinct text) as ``vbcs: warning: ...``."""
    from ..errors import VbcsWarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, VbcsWarning):
            print(f"vbcs: warning: {one_line(str(message))}", file=sys.stderr)
        else:
            _default(message, category, filename, lineno, file, line)

    _default, warnings.showwarning = warnings.showwarning, show
    try:
        with warnings.catch_warnings():
            # numpy's floating-point warnings are noise here: a non-finite result is the divergence guard's
            warnings.simplefilter("ignore", RuntimeWarning)
            warnings.simplefilter("once", VbcsWarning)
            return command(*args)
    except VbcsError as e:
        print(f"vbcs: error: {one_line(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vbcs: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `vbcs keys | head`: the reader has gone; nothing more to say
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error when Python flushes
        return 0
    finally:
        warnings.showwarning = _default


def one_line(text: str) -> str:
    """The text as one line: runs of whitespace collapsed to one space, other control characters
    (an ESC from a file's contents, say) escaped.

    >>> one_line("bad value\\n  in line 3\\x1b[31m")
    'bad value in line 3\\\\x1b[31m'
    """
    text = " ".join(text.split())
    return "".join(c if unicodedata.category(c) not in ("Cc", "Zl", "Zp") else ascii(c)[1:-1] for c in text)


def timing_line(s: dict) -> str:
    """How fast the run went: the real-time factor, or with --realtime the pacing."""
    t = s["timing"]
    if "realtime" in t:
        r = t["realtime"]
        line = (f"{s['steps']} steps paced at {r['dt'] * 1e3:g} ms: latency p50 {r['latency_p50_us']:.0f} us, "
                f"p99 {r['latency_p99_us']:.0f} us, max {r['latency_max_us']:.0f} us, {r['overruns']} overruns")
        if r.get("overruns"):
            line += f" ({r['overrun_fraction']:.1%}, the latest {r['late_max_ms']:.1f} ms late)"
        lab = r.get("lab_round_trip")
        if lab and lab.get("p50_us") is not None:
            line += f"; lab round trip p50 {lab['p50_us']:.0f} us, p99 {lab['p99_us']:.0f} us, {lab['held']} held"
        return line
    rtf = f"{t['real_time_factor']:.1f}x real time" if t["real_time_factor"] else "no steps"
    return (f"{s['steps']} steps of {s['dt'] * 1e3:g} ms in {t['wall_time']:.3f} s ({rtf}, "
            f"{t['us_per_step']:.1f} us/step)")
