"""Start the compile of the hand-coded engine's kernels in a background process.

:func:`in_background` starts ``python -m vbcs_mb.warmup`` (the tiny crossing that compiles every
kernel a run calls into numba's cache) detached: what the first small run on a machine does
while it steps in plain Python itself (docs/performance.md). One at a time per cache folder: a
``vbcs-warm.pid`` file there names the process compiling; :mod:`vbcs_mb.warmup` removes it.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def pid_file() -> Path | None:
    from .stepping import advance_central_difference

    try:
        return Path(advance_central_difference._cache.cache_path) / "vbcs-warm.pid"
    except AttributeError:  # no cache (compiled in memory): nothing to warm
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def in_background(*integrators) -> bool:
    """Start ``python -m vbcs_mb.warmup INTEGRATORS`` detached (its own session, no output) unless one
    is compiling already; True if one runs now."""
    pid = pid_file()
    if pid is None:
        return False
    try:
        if _alive(int(pid.read_text().strip() or 0)):
            return True
    except (OSError, ValueError):
        pass
    try:
        p = subprocess.Popen([sys.executable, "-m", "vbcs_mb.warmup", *integrators], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                             env={**os.environ, "VBCS_KERNELS": "compiled"})
        pid.write_text(f"{p.pid}\n")
    except OSError:
        return False
    return True


