"""``@kernel``: numba's ``njit(cache=True)`` for the hand-coded engine's compiled code, made safe.

Two things numba's cache does not do on its own, done here:

- **Invalidation across files.** A cached function includes the functions it calls, but
  numba checks only its own source file for changes (numba issue #1833): edit
  :func:`vbcs_mb.bridge.geometry.hermite_terms` and :mod:`.stepping`'s cached loop would
  keep the old shape functions. Every kernel's cache entry is therefore stamped with a
  digest of all the files in :data:`SOURCES` (a change in any recompiles them all).
- **A read-only install.** numba caches beside the source (``__pycache__``), else in the
  user's cache folder (``~/.cache/numba``); where neither is writable it refuses to define
  the function. Then the kernel is compiled in memory, each process, instead.

The stamp is added by wrapping numba's cache locators (``CacheImpl._locator_classes``,
``_CacheImpl`` before numba 0.61); if a numba version lays them out differently, kernels fall
back to plain ``cache=True``.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

from numba import njit

PACKAGE = Path(__file__).resolve().parents[1]
# the files whose code ends up in a compiled kernel (tests/test_stepping.py checks the list is complete)
SOURCES = ("engines/banded.py", "engines/contact.py", "engines/coupling.py", "engines/stepping.py", "engines/jit.py",
           "bridge/geometry.py")


@functools.lru_cache(maxsize=None)
def digest(root: Path = PACKAGE, sources: tuple = SOURCES) -> str:
    """sha256 over the kernel sources' contents (read once per process)."""
    h = hashlib.sha256()
    for name in sources:
        h.update(name.encode() + b"\0" + (Path(root) / name).read_bytes())
    return h.hexdigest()


def _ours(py_file) -> bool:
    try:
        return Path(py_file).resolve().is_relative_to(PACKAGE)
    except (OSError, ValueError):
        return False


def _wrap(base):
    """A locator like ``base`` for this package's files, whose source stamp includes :func:`digest`."""

    def get_source_stamp(self):
        return (base.get_source_stamp(self), digest())

    @classmethod
    def from_function(cls, py_func, py_file):
        return base.from_function.__func__(cls, py_func, py_file) if _ours(py_file) else None

    return type(f"Vbcs{base.__name__}", (base,), {"get_source_stamp": get_source_stamp,
                                                   "from_function": from_function})


@functools.lru_cache(maxsize=None)
def install() -> bool:
    """Put the stamped locators first in numba's list (once); False if numba has no such list."""
    try:
        from numba.core import caching

        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # numba >= 0.61 / 0.60
        classes = impl._locator_classes
        wrapped = [_wrap(b) for b in classes if "IPython" not in b.__name__ and "Zip" not in b.__name__]
    except (ImportError, AttributeError, TypeError):
        return False
    classes[:0] = wrapped
    return True


def kernel(fn=None, **options):
    """``@kernel`` / ``@kernel(inline="always")``: ``njit(cache=True, **options)``, stamped and
    falling back to an uncached compile where no cache folder is writable."""
    if fn is None:
        return lambda f: kernel(f, **options)
    install()
    try:
        return njit(cache=True, **options)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return njit(**options)(fn)
