"""``vbcs``: the command line. It only parses and prints: the work is the library's
(:mod:`vbcs_mb.api`). Each command module registers its subcommands; they import what
they need inside their handlers, so ``vbcs --help`` and ``vbcs run`` start fast."""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# One BLAS thread unless the user says otherwise (before numpy is imported): the toolkit's matrices
# are small, and OpenBLAS's threads spin on a loaded machine (a 100-DOF eigh took 0.46 s instead of
# 0.012 s at load 11 on 2 cores; the sweep's workers do the same).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from . import common  # noqa: E402
from .common import guarded  # noqa: E402

# The one table of commands: which module registers each (``register(subparsers)``, setting
# func=handler(args) -> exit code). `vbcs run ...` imports only its own module (view's and sweep's
# imports cost ~50 ms); tests/test_cli_table.py checks that the modules register exactly these.
COMMANDS: dict = {"run": "vbcs_mb.cli.run", "crosscheck": "vbcs_mb.cli.run", "keys": "vbcs_mb.cli.run",
                  "check": "vbcs_mb.cli.run",
                  "hybrid": "vbcs_mb.cli.hybrid", "identify": "vbcs_mb.cli.hybrid",
                  "lab": "vbcs_mb.cli.lab", "tables": "vbcs_mb.cli.hybrid",
                  "bench": "vbcs_mb.cli.bench", "sweep": "vbcs_mb.cli.sweep", "envelope": "vbcs_mb.cli.envelope",
                  "vrths": "vbcs_mb.cli.vrths", "view": "vbcs_mb.cli.view"}
PLUGINS: list = list(dict.fromkeys(COMMANDS.values()))  # the modules, in the table's order


def version() -> str:
    """The installed package's version (as pip knows it)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("vbcs-mb")
    except PackageNotFoundError:
        return "unknown (not installed)"


class _Version(argparse.Action):
    """``--version``: prints ``vbcs VERSION`` and exits; the metadata lookup (importlib.metadata, ~50 ms of a
    run's start) only when asked, not for every parser built."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS, help=None):
        super().__init__(option_strings, dest=dest, default=default, nargs=0,
                         help=help or "show program's version number and exit")

    def __call__(self, parser, namespace, values, option_string=None):
        parser._print_message(f"vbcs {version()}\n", sys.stdout)  # where argparse's own version action prints
        parser.exit()


def parser(command: str | None = None) -> argparse.ArgumentParser:
    """The argument parser: every command, or only ``command``'s module's."""
    ap = argparse.ArgumentParser(prog="vbcs", description="Real-time hybrid testing of vehicle-bridge coupling systems")
    ap.add_argument("--version", action=_Version)
    sub = ap.add_subparsers(dest="command", required=True)
    for name in [COMMANDS[command]] if command in COMMANDS else PLUGINS:
        importlib.import_module(name).register(sub)
    for p in sub.choices.values():  # every command has --quiet and --version
        options = {o for a in p._actions for o in a.option_strings}
        if "--quiet" not in options:
            p.add_argument("--quiet", action="store_true", help="no progress lines: only the result and errors")
        p.add_argument("--version", action=_Version)
    return ap


def main(argv=None) -> int:
    from ..threads import pin

    pin()  # one BLAS thread: the same numbers as a sweep's workers (vbcs_mb/threads.py)
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser(argv[0] if argv else None).parse_args(argv)
    common.QUIET = bool(getattr(args, "quiet", False))
    if common.QUIET:  # the library's own progress lines too (the first compile's: vbcs_mb.engines.jit.notice)
        os.environ["VBCS_PROGRESS"] = "0"
    return guarded(args.func, args)


def console() -> None:
    """The ``vbcs`` command as a program (the console script and ``python -m vbcs_mb.cli``): :func:`main`,
    then :func:`leave` with its exit code. An exception :func:`main` lets through (``SystemExit`` of
    ``--help`` or a usage error, a bug's traceback) ends the process the ordinary way."""
    leave(main())


def leave(code) -> None:
    """End the process with exit code ``code`` as Python's own exit does, less the interpreter's teardown.

    Python's exit (``Py_FinalizeEx``) first joins the threads that are not daemons (``threading._shutdown``,
    which also runs the thread pools' exit hooks), then runs the ``atexit`` handlers (a rerun recording's
    flush, ``weakref.finalize`` callbacks, multiprocessing's children, logging), flushes stdout and stderr,
    and then frees every module and object one by one. The last part is what is skipped here: after a
    Case 2 run it took 0.21-0.27 s (llvmlite's and numba's objects among the million the numerical stack
    leaves; the floor's bare ``import numpy, scipy.linalg, scipy.sparse, numba`` alone takes ~0.17 s to
    tear down), time in which the user waits and nothing is written. Every command closes the files it
    writes itself (a result folder is complete before its command returns: vbcs_mb/resultfolder.py), so
    nothing is lost; what is not run is the ``__del__`` of objects still alive at exit. A flush of
    stdout that fails (a closed pipe) gives exit code 120, as in Python's own exit; a Ctrl-C while the
    threads are joined or the handlers run ends the wait with one line and exit code 130. Only for the
    program: :func:`main` called in a process (the tests, a notebook) returns its code as before."""
    import atexit
    import threading

    code = 0 if code is None else int(code)
    try:
        shutdown = getattr(threading, "_shutdown", None)
        if shutdown is not None:
            shutdown()
        else:  # another Python's layout: join the threads that are not daemons
            for t in threading.enumerate():
                if t is not threading.current_thread() and not t.daemon:
                    t.join()
        atexit._run_exitfuncs()
    except KeyboardInterrupt:  # a Ctrl-C while threads or exit handlers finish: stop waiting, say so in one line
        print("vbcs: interrupted while finishing (threads and exit handlers left unfinished)", file=sys.stderr)
        code = 130
    for stream in (sys.stdout, sys.stderr):
        try:
            if stream is not None:
                stream.flush()
        except (OSError, ValueError):
            if stream is sys.stdout:
                code = 120
    os._exit(code % 256)


__all__ = ["COMMANDS", "console", "leave", "main", "parser", "guarded", "version"]
