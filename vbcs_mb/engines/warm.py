"""The first run on a machine: plain Python while the kernels compile in a background process.

:func:`first_run_in_python` decides, for each hand-coded engine built, whether its run steps
through the kernels as plain Python (a cold cache and a small run) or compiles them.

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


def first_run_in_python(setup, integrator: str, method) -> bool:
    """Whether this run steps through the kernels as plain Python (:func:`vbcs_mb.engines.jit.python`), and
    set that mode: where the kernels are not compiled yet (the first run after an install or an
    update) and the run is small enough that plain Python takes less time than compiling them
    (~12 s of CPU); the compile then runs in a background process (:func:`in_background`) for the next runs.
    ``VBCS_KERNELS=compiled`` or ``python`` forces either; a paced run compiles (:class:`jit.compiled_only`)."""
    from . import jit
    from .coupling import contact_forces
    from .stepping import ADVANCE

    force = os.environ.get("VBCS_KERNELS", "") or ("compiled" if jit._compiled_only else "")
    k = ADVANCE.get(method, contact_forces)  # the compiled loop of the integrator (``method``), else the contacts
    cold = force != "python" and jit.cold(k)
    on = force == "python" or (force != "compiled" and cold and python_seconds(setup) < PYTHON_BUDGET)
    jit.set_python_mode(on)
    if on and cold:
        in_background(integrator)
        if not _said:  # one line for the command, not one per build of a verified run
            _said.append(True)
            runs, what = (VERIFIED, " with its verification's runs") if setup.verify == "level" else (1, "")
            jit.notice(f"vbcs: first run on this machine: the compiled kernels build in the background (about "
                       f"{jit.COMPILE_ESTIMATE} of CPU, once); meanwhile this run steps in plain Python "
                       f"(~{runs * python_seconds(setup):.1f} s{what})")
    elif cold:
        jit.announce_compiles()
    return on


_said: list = []  # non-empty: this process has said it steps in plain Python
VERIFIED = 1 + 2 + 4  # a verified run's steps, in runs at its step: at dt, dt/2 and (mostly) dt/4
PYTHON_BUDGET = 3.0  # s: a plain-Python run estimated below this beats the first compile
PYTHON_STEP = (250e-6, 100e-6)  # s per step, and per contact per step, of a plain-Python run (Case 1: 0.4 s, 2: 48 s)


def python_seconds(setup) -> float:
    """Estimated time of a plain-Python run of ``setup`` (:data:`PYTHON_STEP`)."""
    return setup.n_steps * (PYTHON_STEP[0] + PYTHON_STEP[1] * len(setup.vehicle.contacts))
