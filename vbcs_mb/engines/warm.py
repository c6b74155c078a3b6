"""Compile the hand-coded engine's kernels into numba's cache, in a background process.

``python -m vbcs_mb.engines.warm [INTEGRATOR ...]`` runs a tiny crossing (one coarse span, a
sprung mass, rough track, 0.2 s) with each integrator's compiled loop (default: central
differences) into a temporary folder: every kernel a run calls, with the argument types every
run has, compiles and is cached, so later runs load them (docs/performance.md). It is what
the first small run on a machine starts (:func:`in_background`) while it steps in plain
Python itself; it can also be run once after installing, e.g. in an image's build.

One at a time per cache folder: a ``vbcs-warm.pid`` file there names the process compiling.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

SCENARIO = """\
[bridge]
elements_per_span = 6

[vehicle]
model = "sdof"

[run]
t_end = 0.2

[roughness]
class = "paper"

[handcoded]
integrator = "{integrator}"
"""


def _pid_file() -> Path | None:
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
    """Start ``python -m vbcs_mb.engines.warm INTEGRATORS`` detached (its own session, no output) unless one
    is compiling already; True if one runs now."""
    pid_file = _pid_file()
    if pid_file is None:
        return False
    try:
        if _alive(int(pid_file.read_text().strip() or 0)):
            return True
    except (OSError, ValueError):
        pass
    try:
        p = subprocess.Popen([sys.executable, "-m", "vbcs_mb.engines.warm", *integrators], stdin=subprocess.DEVNULL,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                             env={**os.environ, "VBCS_KERNELS": "compiled"})
        pid_file.write_text(f"{p.pid}\n")
    except OSError:
        return False
    return True


def warm(integrators=("central_difference",)) -> None:
    """Run the tiny crossing with each integrator, compiled, into a temporary folder."""
    os.environ["VBCS_KERNELS"] = "compiled"
    from .. import api

    with tempfile.TemporaryDirectory(prefix="vbcs-warm-") as tmp:
        for name in integrators:
            path = Path(tmp) / f"warm_{name}.toml"
            path.write_text(SCENARIO.format(integrator=name))
            api.run(path, out=Path(tmp) / name)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        warm(tuple(argv) or ("central_difference",))
    finally:
        pid_file = _pid_file()
        try:
            if pid_file is not None and pid_file.read_text().strip() == str(os.getpid()):
                pid_file.unlink()
        except OSError:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
