"""``@kernel``: numba's ``njit(cache=True)`` for the hand-coded engine's compiled code, made safe.

Two things numba's cache does not do on its own, done here:

- **Invalidation across files.** A cached function includes the functions it calls, but
  numba checks only its own source file for changes (https://github.com/numba/numba/issues/1833): edit
  :func:`vbcs_mb.bridge.geometry.hermite_terms` and :mod:`.stepping`'s cached loop would
  keep the old shape functions. Every kernel's cache entry is therefore stamped with a
  digest of all the files in :data:`SOURCES` (a change in any recompiles them all).
- **A read-only install.** numba caches beside the source (``__pycache__``), else in the
  user's cache folder (``~/.cache/numba``); where neither is writable it refuses to define
  the function. Then the kernel is compiled in memory, each process, instead. A cache entry
  that cannot be written (a full disk, ``ulimit -f``) is skipped, not a traceback.

The stamp is added by wrapping numba's cache locators (``CacheImpl._locator_classes``,
``_CacheImpl`` before numba 0.61); if a numba version lays them out differently, kernels fall
back to plain ``cache=True``.

And one thing numba's cache does slowly: before it loads a cached function it "refreshes"
its compiler, importing and registering every typing and lowering rule it has (numba.np,
numba.cpython, the typed containers...): 0.3 s of CPU on the first cached function of a
process, more than a whole Case 1 run. Loading machine code needs none of them, only
numba's runtime (NRT) for the arrays a kernel allocates. :func:`install` makes the cache of
*our* kernels initialise just that (:func:`.loading.lean_load`); a compile (a cache miss) refreshes
the compiler itself, as before. ``VBCS_NUMBA_FULL_REFRESH=1`` turns this off. What else a load skips
(the runtime's compile, the linking module's parse): :mod:`.loading`.
"""

from __future__ import annotations

import functools
import hashlib
import os
import types
from pathlib import Path

from numba import njit
from numba.core.dispatcher import Dispatcher

PACKAGE = Path(__file__).resolve().parents[1]
# the files whose code ends up in a compiled kernel (tests/test_stepping.py checks the list is complete)
SOURCES = ("engines/banded.py", "engines/contact.py", "engines/coupling.py", "engines/stepping.py", "engines/stepcall.py",
           "engines/jit.py", "bridge/geometry.py")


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
        from .loading import lean_load

        cache.load_overload = lean_load(cache.load_overload)
    _quiet_saves(cache)
    return True


def _quiet_saves(cache_class) -> None:
    """A cache entry that cannot be written (a full disk, a file-size limit) is not an error: the kernel is
    compiled and runs, only uncached (numba itself swallows such errors on Windows only)."""
    save = cache_class.save_overload
    if getattr(save, "vbcs_quiet", False):
        return

    def save_overload(self, sig, data):
        try:
            save(self, sig, data)
        except OSError:
            pass

    save_overload.vbcs_quiet = True
    cache_class.save_overload = save_overload


def kernel(fn=None, **options):
    """``@kernel`` / ``@kernel(inline="always")``: ``njit(cache=True, **options)``, stamped, its cache set up
    when first used (:class:`_LazyCache`) and falling back to an uncached compile where no cache folder
    is writable."""
    if fn is None:
        return lambda f: kernel(f, **options)
    install()
    d = njit(**options)(fn)
    d._cache = _LazyCache(d)
    _remember_named_tuples(d)
    return d


class _LazyCache:
    """A kernel's numba cache, made when first used (a compile or a load), not when the module is imported:
    setting one up (finding and testing its folder, the source stamp) costs ~2 ms a kernel, and a run
    uses half of the 24. Where no cache folder is writable, the kernel compiles in memory instead."""

    def __init__(self, d):
        self._d = d

    def _real(self):
        d = self._d
        try:
            d.enable_caching()  # replaces d._cache with numba's FunctionCache
        except RuntimeError:  # "cannot cache function ...: no locator available"
            from numba.core.caching import NullCache

            d._cache = NullCache()
        return d._cache

    def __getattr__(self, name):
        return getattr(self._real(), name)


def _remember_named_tuples(d, keep: int = 4) -> None:
    """Type a named tuple argument once per object, not per call: numba's dispatcher has no fast path for
    named tuples and types each of their fields in Python on every call (17 of the 35 us of a call
    of the stepping loop from Python, Case 2: the Coupling's 23 fields). The same object has the same
    type (a tuple is immutable; its arrays keep their dtype, dimensions and layout), so the type of the
    last few named tuples seen is kept, with the objects (so their ids stay theirs)."""
    typeof = getattr(d, "typeof_pyval", None)
    if typeof is None:
        return
    seen = []

    def typeof_pyval(val):
        if not isinstance(val, tuple) or type(val) is tuple:
            return typeof(val)
        for v, t in seen:
            if v is val:
                return t
        t = typeof(val)
        seen.insert(0, (val, t))
        del seen[keep:]
        return t

    d.typeof_pyval = typeof_pyval


# ------------------------------------------------------------------ the same kernels, in plain Python
_PY: dict = {}
_GLOBALS: dict = {}
_python_mode: list = []  # non-empty: the callers run kernels as plain Python (:func:`impl`)


def python(k):
    """The kernel ``k`` as plain Python: its function over a copy of its module's globals in which every
    kernel is replaced by its plain-Python version, so calling it compiles nothing. The same
    operations in the same order as the compiled code (numba contracts no multiply-adds without
    ``fastmath``), so the same numbers; anything not a kernel is returned as it is.

    >>> f = kernel(lambda x: 2 * x)
    >>> python(f)(21), f.signatures                   # nothing was compiled
    (42, [])
    """
    if not isinstance(k, Dispatcher):
        return k
    f = _PY.get(k)
    if f is None:
        py = k.py_func
        f = _PY[k] = types.FunctionType(py.__code__, _python_globals(py.__globals__), py.__name__, py.__defaults__,
                                        py.__closure__)
    return f


def _python_globals(g: dict) -> dict:
    d = _GLOBALS.get(id(g))
    if d is None:
        d = _GLOBALS[id(g)] = dict(g)
        for name, v in g.items():
            if isinstance(v, Dispatcher):
                d[name] = python(v)
    return d


_compiled_only: list = []  # non-empty: no plain-Python runs (a paced loop needs the compiled speed)


class compiled_only:
    """``with compiled_only(on):`` engines built inside compile their kernels rather than run them as plain
    Python on a cold cache (:func:`vbcs_mb.engines.warm.first_run_in_python`): a loop paced to the
    wall clock (``--realtime``) needs the compiled speed from its first step."""

    def __init__(self, on: bool = True):
        self.on = bool(on)

    def __enter__(self):
        if self.on:
            _compiled_only.append(True)
        return self

    def __exit__(self, *exc):
        if self.on:
            _compiled_only.pop()
        return False


class plain_python:
    """``with plain_python(on):`` Python callers get the plain-Python kernels (:func:`impl`) inside, the mode before
    after it. For the calls a run makes once (a build's first step, from Python, of an engine a compiled loop
    then steps): each compiled kernel's first call loads its machine code from numba's cache (~5-10 ms with
    the dispatcher's typing), while the same operations in plain Python take 0.02-6 ms on Case 1 and Case 2
    (Case 2's 80 contacts the longest), and give the same numbers (the kernels' rule: :func:`python`)."""

    def __init__(self, on: bool = True):
        self.on = bool(on)

    def __enter__(self):
        import numpy as np

        self._before, self._errors = list(_python_mode), None
        if self.on and not _compiled_only:  # compiling every kernel a run may call (the warm-up): compiled here too
            set_python_mode(True)
            self._errors = np.seterr(all="ignore")  # silent like the compiled code: a non-finite start is the guard's
        return self

    def __exit__(self, *exc):
        import numpy as np

        _python_mode[:] = self._before
        if self._errors is not None:
            np.seterr(**self._errors)
        return False


def once(k):
    """What a Python caller calls for kernel ``k`` called once a run (:class:`plain_python`): its plain-Python
    version, or ``k`` itself where every kernel compiles (:class:`compiled_only`)."""
    return k if _compiled_only else python(k)


def set_python_mode(on: bool) -> None:
    """Make :func:`impl` hand out the plain-Python kernels (``on``) or the compiled ones."""
    _python_mode[:] = [True] if on else []


def python_mode() -> bool:
    return bool(_python_mode)


def impl(k):
    """What a Python caller calls for kernel ``k``: ``k`` itself, or in plain-Python mode :func:`python`\\ (k)."""
    return python(k) if _python_mode else k


def cold(k) -> bool:
    """True if calling kernel ``k`` would compile it: nothing compiled in this process and no entry in its
    cache for the current sources (the stamp of :func:`digest`)."""
    if k.overloads:
        return False
    cache = getattr(k, "_cache", None)
    try:
        return not cache._cache_file._load_index()
    except Exception:  # noqa: BLE001 - no cache (an in-memory kernel) or another numba layout: assume it compiles
        return True


def notice(line: str) -> None:
    """A progress line on stderr, where someone watches: a terminal, or ``VBCS_PROGRESS=1``; never with
    ``VBCS_PROGRESS=0`` (what ``--quiet`` sets)."""
    import sys

    wanted = os.environ.get("VBCS_PROGRESS", "")
    if wanted != "0" and (wanted or sys.stderr.isatty()):
        print(line, file=sys.stderr, flush=True)


COMPILE_ESTIMATE = "40-60 s"  # the first run's compile on a 2-core machine (docs/performance.md: the warm-up 57 s of CPU at load ~1, 2026-12-24)


@functools.lru_cache(maxsize=None)
def announce_compiles() -> None:
    """From now on, say (:func:`notice`) when a kernel of this package compiles and how long it took."""
    import time

    from numba.core import event

    class Listener(event.Listener):
        depth, first = 0, True

        def on_start(self, ev):
            self.depth += 1
            if self.depth == 1 and _ours(getattr(ev.data.get("dispatcher"), "py_func", None).__code__.co_filename):
                if Listener.first:
                    notice(f"vbcs: compiling the engine's kernels for this machine, once (about {COMPILE_ESTIMATE} "
                           f"in all; later runs load them from numba's cache)")
                    Listener.first = False
                self.t0 = time.perf_counter()
                notice(f"vbcs:   compiling {ev.data['dispatcher'].py_func.__name__} ...")

        def on_end(self, ev):
            self.depth -= 1
            if self.depth == 0 and hasattr(self, "t0"):
                notice(f"vbcs:   ... {ev.data['dispatcher'].py_func.__name__} done in "
                       f"{time.perf_counter() - self.t0:.1f} s")
                del self.t0

    event.register("numba:compile", Listener())
