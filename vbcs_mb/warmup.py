"""Compile the hand-coded engine's kernels into numba's cache: ``python -m vbcs_mb.warmup [INTEGRATOR ...]``.

Runs a tiny crossing (one coarse span, a sprung mass, rough track, 0.2 s) with each integrator's
compiled loop (default: central differences) into a temporary folder: every kernel a run calls,
with the argument types every run has, compiles and is cached, so later runs load them
(docs/performance.md). First it writes the package's own bytecode (:func:`vbcs_mb.bytecode.bytecode`), as ``pip
install`` does for an installed package: an editable install under ``PYTHONDONTWRITEBYTECODE``
never has it, and every run then compiles its ~70 modules from source (~0.15 s of a run's CPU). The first small run on a machine starts it in the background
(:func:`vbcs_mb.engines.warm.in_background`) while it steps in plain Python itself; it can also
be run once after installing (an image's build, a cluster's set-up).
"""

from __future__ import annotations

import os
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


def warm(integrators=("central_difference",)) -> None:
    """The package's bytecode, then the tiny crossing with each integrator, compiled, into a temporary folder."""
    from .bytecode import bytecode

    os.environ["VBCS_KERNELS"] = "compiled"
    bytecode()
    from . import api
    from .engines.jit import compiled_only

    # compiled_only: the build's first step compiled too (a run takes it in plain Python, :class:`~.jit.plain_python`;
    # the Newmark integrator and the step-by-step calls use those kernels at every step)
    with tempfile.TemporaryDirectory(prefix="vbcs-warm-") as tmp, compiled_only():
        for name in integrators:
            path = Path(tmp) / f"warm_{name}.toml"
            path.write_text(SCENARIO.format(integrator=name))
            api.run(path, out=Path(tmp) / name)


def main(argv=None) -> int:
    from .engines.warm import pid_file

    argv = list(sys.argv[1:] if argv is None else argv)
    from .engines.integrators import INTEGRATORS

    if any(a in ("-h", "--help") for a in argv):
        print(f"usage: python -m vbcs_mb.warmup [INTEGRATOR ...]  (of {', '.join(sorted(INTEGRATORS))}; "
              "default central_difference): compile the engine's kernels into numba's cache")
        return 0
    unknown = [a for a in argv if a not in INTEGRATORS]
    if unknown:
        print(f"vbcs_mb.warmup: unknown integrator {unknown[0]!r}: expected one of {', '.join(sorted(INTEGRATORS))}",
              file=sys.stderr)
        return 2
    try:
        warm(tuple(argv) or ("central_difference",))
    finally:
        pid = pid_file()
        try:
            if pid is not None and pid.read_text().strip() == str(os.getpid()):
                pid.unlink()
        except OSError:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
