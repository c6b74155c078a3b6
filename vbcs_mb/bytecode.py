"""The package's own bytecode: written once (:func:`bytecode`, by ``python -m vbcs_mb.warmup``), checked by
``vbcs bench`` (:func:`bytecode_cached`).

``pip install`` writes every module's ``.pyc`` for an installed package; an editable install never has
them where Python does not write them as it imports (``PYTHONDONTWRITEBYTECODE``, a read-only tree), and
every run then compiles the package's ~70 modules from source (~0.15 s of a run's CPU; docs/performance.md).
"""

from __future__ import annotations

from pathlib import Path


def bytecode() -> bool:
    """Write the ``.pyc`` of every module of this package that has none or an outdated one (``compileall``, as
    pip does at install; where Python looks for it, ``sys.pycache_prefix`` included); False if some could not
    be written (a read-only install: its runs compile from source, nothing else changes)."""
    import compileall

    try:
        return bool(compileall.compile_dir(str(Path(__file__).parent), quiet=2, workers=1))
    except OSError:
        return False


def bytecode_cached() -> bool:
    """Whether every module of this package has its ``.pyc`` where Python looks for it (what
    :func:`bytecode` writes; ``vbcs bench`` says when not)."""
    import importlib.util

    try:
        return all(Path(importlib.util.cache_from_source(str(f))).exists()
                   for f in Path(__file__).parent.rglob("*.py"))
    except (NotImplementedError, ValueError):  # no bytecode cache in this interpreter
        return False
