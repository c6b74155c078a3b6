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

And one thing numba's cache does slowly: before it loads a cached function it "refreshes"
its compiler, importing and registering every typing and lowering rule it has (numba.np,
numba.cpython, the typed containers...): 0.3 s of CPU on the first cached function of a
process, more than a whole Case 1 run. Loading machine code needs none of them, only
numba's runtime (NRT) for the arrays a kernel allocates. :func:`install` makes the cache of
*our* kernels initialise just that (:func:`_lean_load`); a compile (a cache miss) refreshes
the compiler itself, as before. ``VBCS_NUMBA_FULL_REFRESH=1`` turns this off.
"""

from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from numba import njit

PACKAGE = Path(__file__).resolve().parents[1]
# the files whose code ends up in a compiled kernel (tests/test_stepping.py checks the list is complete)
SOURCES = ("engines/banded.py", "engines/coupling.py", "engines/stepping.py", "engines/jit.py", "bridge/geometry.py")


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


def _lean_load(full):
    """numba's ``Cache.load_overload`` that, for this package's kernels, initialises only the runtime
    instead of refreshing the whole compiler (module docstring); ``full`` is numba's own."""
    from numba.core.runtime import nrt

    def load_overload(self, sig, target_context):
        if not type(getattr(self._impl, "locator", None)).__name__.startswith("Vbcs"):
            return full(self, sig, target_context)
        nrt.rtsys.initialize(target_context)
        with self._guard_against_spurious_io_errors():
            return self._load_overload(sig, target_context)

    load_overload.full = full
    return load_overload


@functools.lru_cache(maxsize=None)
def install() -> bool:
    """Put the stamped locators first in numba's list and make their loads lean (once); False if
    numba has no such list."""
    try:
        from numba.core import caching

        impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # numba >= 0.61 / 0.60
        classes = impl._locator_classes
        wrapped = [_wrap(b) for b in classes if "IPython" not in b.__name__ and "Zip" not in b.__name__]
        cache = caching.Cache
        lean = (os.environ.get("VBCS_NUMBA_FULL_REFRESH", "") in ("", "0") and callable(cache.load_overload)
                and hasattr(cache, "_load_overload") and hasattr(cache, "_guard_against_spurious_io_errors"))
    except (ImportError, AttributeError, TypeError):
        return False
    classes[:0] = wrapped
    if lean:
        cache.load_overload = _lean_load(cache.load_overload)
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
