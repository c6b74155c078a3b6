"""How a cached kernel of this package is loaded: numba's load less what loading machine code does not need.

A cached kernel's load (numba's ``Cache.load_overload``) did three things a run need not pay for, measured on
a Case 2 run (2-core AMD EPYC, in-process timers, load ~1): it refreshed the whole compiler (0.3 s, see
:mod:`.jit`), compiled numba's runtime (NRT) atomics in every process (~50 ms), and for each of the 9
kernels a run loads parsed the LLVM bitcode kept for linking the kernel into *other* compiles and walked its
symbols in Python (~6 ms a kernel, ~55 ms a run). Here:

- :func:`lean_load`: only the runtime is initialised (:func:`runtime`), not the compiler;
- :func:`runtime`: the runtime's machine code is kept in the kernels' cache folder and loaded (~6 ms);
- :func:`_lean_unserialize`: the linking bitcode is parsed when something links with the kernel (a compile
  that calls it), not at the load; the symbols it defines (the names the execution engine is told of, for
  the entry points' lookup) are read from a list kept beside the cache, written by the first load that
  walked them the ordinary way.

Every kept file is named by a digest of what it depends on and checked whole (its own digest) before use;
anything unexpected (another numba's layout, a file that cannot be read or written) falls back to numba's
own way. ``VBCS_NUMBA_FULL_REFRESH=1`` turns all of it off.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def lean_load(full):
    """numba's ``Cache.load_overload`` for this package's kernels (:mod:`.jit`'s stamped locators): the runtime
    initialised (:func:`runtime`) instead of the whole compiler refreshed, the library unserialised lean
    (:func:`_lean_unserialize`); ``full`` is numba's own, used for every other function."""

    def load_overload(self, sig, target_context):
        if not type(getattr(self._impl, "locator", None)).__name__.startswith("Vbcs"):
            return full(self, sig, target_context)
        folder = getattr(self, "_cache_path", None)
        runtime(target_context, folder)
        codegen = target_context.codegen()
        plain = codegen.unserialize_library
        if folder is not None and "unserialize_library" not in vars(codegen):
            codegen.unserialize_library = lambda state: _lean_unserialize(codegen, state, Path(folder), plain)
        try:
            with self._guard_against_spurious_io_errors():
                return self._load_overload(sig, target_context)
        finally:
            vars(codegen).pop("unserialize_library", None)

    load_overload.full = full
    return load_overload


def runtime(target_context, folder=None) -> None:
    """Initialise numba's runtime (NRT) for loading cached kernels, once a process. numba compiles the runtime's
    atomic reference counts (a small LLVM module) in every process that uses it: ~50 ms of CPU, a tenth of what a
    Case 2 run adds to its imports. With ``folder`` (the kernels' cache folder) that machine code is kept there
    (``vbcs-nrt-KEY.bin``) and loaded instead (~6 ms). KEY digests what the code depends on: the module's IR
    text (numba's version and its settings are in it), the target (triple, CPU name, features) and the LLVM
    version; a file that is not whole (its digest) or cannot be read or written is compiled as numba does. The
    kept code is unserialised as a kernel's is (:func:`_lean_unserialize`: its symbols from their kept list, its
    bitcode parsed when a compile links the runtime in): ~4 ms less of the first load."""
    from numba.core.runtime import nrt, nrtdynmod

    if nrt.rtsys._init:
        return
    compile_nrt = nrtdynmod.compile_nrt_functions
    if folder is not None:
        nrtdynmod.compile_nrt_functions = lambda ctx: _cached_nrt(ctx, Path(folder), compile_nrt)
    try:
        nrt.rtsys.initialize(target_context)
    finally:
        nrtdynmod.compile_nrt_functions = compile_nrt


def _cached_nrt(ctx, folder: Path, compile_nrt):
    """The runtime's library (what ``nrtdynmod.compile_nrt_functions`` returns) from ``folder``, or compiled and
    kept there (:func:`runtime`)."""
    import llvmlite.binding as ll
    from numba.core.runtime import nrtdynmod

    try:
        ir_mod, library = nrtdynmod.create_nrt_module(ctx)
        codegen = ctx.codegen()
        key = hashlib.sha256(repr((str(ir_mod), codegen.magic_tuple(), ll.llvm_version_info)).encode()).hexdigest()
    except Exception:  # noqa: BLE001 - another numba layout: numba's own way
        return compile_nrt(ctx)
    path = folder / f"vbcs-nrt-{key[:24]}.bin"
    parts = _read(path)
    if parts is not None and len(parts) == 2:  # unserialised lean, as a kernel is (its bitcode parsed when linked)
        return _lean_unserialize(codegen, ("nrt", "object", tuple(parts)), folder, codegen.unserialize_library)
    library.enable_object_caching()
    library.add_ir_module(ir_mod)
    library.finalize()
    try:
        _, _, (obj, bitcode) = library.serialize_using_object_code()
        _write(path, [bytes(obj), bytes(bitcode)])
    except (ValueError, TypeError):
        pass
    return library


def _lean_unserialize(codegen, state, folder: Path, plain):
    """``codegen.unserialize_library(state)`` of a kernel cached as object code, as numba's
    (``CPUCodeLibrary._unserialize``) but with the linking module parsed when first linked and the defined
    symbols from ``vbcs-symbols-KEY.bin`` (KEY: the object code's digest), kept by the first load; ``plain``:
    numba's own, for anything else."""
    try:
        name, kind, (object_code, shared_bitcode) = state
    except (TypeError, ValueError):
        return plain(state)
    engine = getattr(codegen, "_engine", None)
    if kind != "object" or not isinstance(getattr(engine, "_defined_symbols", None), set) or not all(
            hasattr(codegen._library_class, a) for a in LIBRARY_API):
        return plain(state)
    path = folder / f"vbcs-symbols-{hashlib.sha256(object_code).hexdigest()[:24]}.bin"
    names = _read(path)
    if names is None:  # numba's own load, then keep the symbols it told the engine of (its own rule)
        library = plain(state)
        mod = library._shared_module
        if mod is not None:
            _write(path, sorted({g.name.encode() for group in (mod.functions, mod.global_variables) for g in group
                                 if not g.is_declaration}))
        return library
    library = codegen.create_library(name)
    library.enable_object_caching()
    library._set_compiled_object(object_code)
    library._get_module_for_linking = lambda: _linking_module(library, shared_bitcode)
    library._finalize_final_module()
    codegen._engine._defined_symbols.update(n.decode() for n in names)
    return library


LIBRARY_API = ("enable_object_caching", "_set_compiled_object", "_finalize_final_module", "_get_module_for_linking")


def _linking_module(library, bitcode):
    """The library's module for linking into another compile, parsed from its bitcode at the first use."""
    import llvmlite.binding as ll

    if library._shared_module is None:
        library._shared_module = ll.parse_bitcode(bitcode)
    return type(library)._get_module_for_linking(library)


def _read(path: Path):
    """The byte strings of a file :func:`_write` wrote, or None (absent, unreadable, not whole)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    body = data[32:]
    if len(data) < 32 or hashlib.sha256(body).digest() != data[:32]:
        return None
    parts, at = [], 0
    while at < len(body):
        n = int.from_bytes(body[at:at + 8], "little")
        parts.append(body[at + 8:at + 8 + n])
        at += 8 + n
    return parts if at == len(body) else None


def _write(path: Path, parts) -> None:
    """Byte strings into ``path`` with their digest, atomically; nothing where it cannot be written."""
    body = b"".join(len(p).to_bytes(8, "little") + p for p in parts)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(hashlib.sha256(body).digest() + body)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass


PREFETCH_KEEP = 2  # cached signatures of one kernel loaded ahead at most (a run's kernels have one each)


def prefetch(kernels):
    """Load the cached machine code of ``kernels`` (this package's dispatchers) in a daemon thread, while the
    caller builds the run in Python: the link of a kernel's object code (llvmlite, without the GIL) beside the
    build instead of after it (Case 2's time loop: ~23 ms a load). Only what the kernel's cache index holds
    for this machine is loaded (a load, never a compile: :func:`_load_cached`); a kernel the run then calls
    finds its code there, or waits for numba's compiler lock while it is being loaded, or loads it itself as
    before. Returns the thread (None: nothing to load)."""
    import threading

    if not kernels:
        return None
    t = threading.Thread(target=_load_cached, args=(tuple(kernels),), name="vbcs-kernel-prefetch", daemon=True)
    t.start()
    return t


def _load_cached(kernels) -> None:
    """Each kernel's cached overloads, loaded as numba's ``Dispatcher.compile`` loads a cache hit, under its
    compiler lock; any failure leaves the kernel to load (or compile) on its first call, as without this."""
    from numba.core.compiler_lock import global_compiler_lock

    for d in kernels:
        try:
            with global_compiler_lock:
                cache = d._cache
                cache = cache._real() if hasattr(cache, "_real") else cache  # jit._LazyCache: set it up now
                index = cache._cache_file._load_index()
                for key in list(index)[:PREFETCH_KEEP]:
                    sig = tuple(key[0])
                    if sig in d.overloads:
                        continue
                    cres = cache.load_overload(sig, d.targetctx)  # None: not for this machine, or unreadable
                    if cres is None:
                        continue
                    d._cache_hits[sig] += 1  # a cache hit, as the dispatcher counts it (its stats)
                    if not cres.objectmode:
                        d.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
                    d.add_overload(cres)
        except Exception:  # noqa: BLE001 - another numba's layout, a cache folder gone: the first call loads it
            continue
