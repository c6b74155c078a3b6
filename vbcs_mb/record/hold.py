"""How long a live view stays up after its test: until the operator closes it, or a bounded time.

On a terminal: until Enter or Ctrl-C (or ``--rerun-live-hold`` s). Without one (a script, a scheduler, CI:
stdin is not a terminal) nobody can press a key, so it stays :data:`HOLD` s (60) unless
``--rerun-live-hold`` says otherwise, and a non-interactive run never hangs. SIGTERM closes it too.
The test's results are written before the wait starts; closing it changes nothing in them.
"""

from __future__ import annotations

import signal
import sys
import threading
import time

HOLD = 60.0  # s the view stays up after the test when nobody is at a terminal to close it


def wait_for_close(url, hold, log, stdin=None, alive=lambda: True) -> None:
    """Wait ``hold`` s (None: forever on a terminal, else :data:`HOLD`), or until Enter (on a terminal),
    Ctrl-C or SIGTERM, or until ``alive()`` turns false; ``log`` gets one line saying so first."""
    stdin = sys.stdin if stdin is None else stdin
    try:
        tty = bool(stdin.isatty())
    except (AttributeError, ValueError):  # closed or replaced stdin
        tty = False
    if hold is None:
        hold = float("inf") if tty else HOLD
    if not hold > 0:
        return
    how = "press Enter or Ctrl-C to close it" if tty else "Ctrl-C closes it"
    until = "" if hold == float("inf") else f" for {hold:g} s (--rerun-live-hold)"
    log(f"live view: the test is over; still serving {url}{until}: {how}")
    stop = threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        end = time.monotonic() + hold
        while not stop.is_set() and alive() and time.monotonic() < end:
            if tty:
                import select

                if select.select([stdin], [], [], 0.2)[0]:
                    stdin.readline()
                    return
            else:
                stop.wait(0.2)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
