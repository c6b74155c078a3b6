"""A cached kernel's lean load (vbcs_mb.engines.loading): the runtime's code and the symbol lists kept in the
cache folder, the linking bitcode parsed only when something links with the kernel, and numba's own way
wherever a kept file is missing or not whole. Each step is a fresh process on one fresh cache folder."""

import os
import subprocess
import sys

from conftest import ROOT

# a fresh process: load banded._matvec (compiling it on an empty cache), report how it was loaded, run it, then
# compile a new function that calls it (numba links the loaded kernel's module into the new one)
CHILD = r"""
import numpy as np
from numba import njit
from numba.core.runtime import nrt
from vbcs_mb.engines import banded
ab, hi, x, out = np.array([[2.0, 3.0, 4.0], [1.0, 5.0, 0.0]]), np.array([1, 1, 0]), np.array([1.0, 2.0, 3.0]), np.empty(3)
banded._matvec(ab, hi, x, out)
lib = banded._matvec.overloads[banded._matvec.signatures[0]].library
parsed = lib._shared_module is not None
@njit
def twice(ab, hi, x, out):
    banded._matvec(ab, hi, x, out)
    return 2.0 * out
y = twice(ab, hi, x, np.empty(3))
print(out.tolist(), y.tolist(), parsed, lib._shared_module is not None, nrt.rtsys._init)
"""
EXPECTED = "[4.0, 22.0, 22.0] [8.0, 44.0, 44.0]"  # [[2,1,0],[1,3,5],[0,5,4]] @ [1,2,3], and twice that


def _child(cache) -> str:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "VBCS_KERNELS": "compiled"}
    env.pop("VBCS_NUMBA_FULL_REFRESH", None)
    r = subprocess.run([sys.executable, "-c", CHILD], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def test_kept_runtime_and_symbols_load_the_same_kernel_and_link_it(tmp_path):
    from vbcs_mb.engines.loading import _read

    kept = lambda pattern: sorted(tmp_path.rglob(pattern))  # noqa: E731
    # compiled here (the load tried first initialised the runtime: its code kept)
    assert _child(tmp_path) == f"{EXPECTED} True True True"
    assert len(kept("vbcs-nrt-*.bin")) == 1 and kept("vbcs-symbols-*.bin") == []
    # the first load from the cache: numba's own unserialise (its bitcode parsed); its symbols kept, and the
    # runtime's (loaded from its kept code the same way)
    assert _child(tmp_path) == f"{EXPECTED} True True True"
    (nrt,), symbols = kept("vbcs-nrt-*.bin"), kept("vbcs-symbols-*.bin")
    names = [set(_read(f)) for f in symbols]
    assert len(symbols) == 2 and any(b"cpython" in b"".join(n) for n in names)  # the entry points' names
    assert any(b"NRT_incref" in n for n in names)  # the runtime's reference counts
    # from the kept symbols: the bitcode not parsed by the load, only when the new function links the kernel
    # and the runtime (its result array); the runtime's file cut short (not whole): compiled as numba does, and
    # kept whole again; then loaded lean from it again
    nrt.write_bytes(nrt.read_bytes()[:-1])
    assert _child(tmp_path) == f"{EXPECTED} False True True"
    assert len(_read(nrt)) == 2 and kept("*.tmp") == []
    assert _child(tmp_path) == f"{EXPECTED} False True True"
    assert len(kept("vbcs-symbols-*.bin")) == 2


# a fresh process: banded._matvec's cached code loaded ahead in a thread (loading.prefetch), then called
PREFETCH = r"""
import numpy as np
from vbcs_mb.engines import banded, loading
k = banded._matvec
loading.prefetch([k]).join()
ahead = len(k.signatures)
ab, hi, x, out = np.array([[2.0, 3.0, 4.0], [1.0, 5.0, 0.0]]), np.array([1, 1, 0]), np.array([1.0, 2.0, 3.0]), np.empty(3)
k(ab, hi, x, out)
print(out.tolist(), ahead, len(k.signatures), sum(k._cache_misses.values()))
"""


def test_a_prefetch_loads_what_the_cache_holds_and_never_compiles(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "VBCS_KERNELS": "compiled"}
    env.pop("VBCS_NUMBA_FULL_REFRESH", None)

    def child():
        r = subprocess.run([sys.executable, "-c", PREFETCH], cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode == 0, r.stderr
        return r.stdout.strip()

    # an empty cache: nothing loaded ahead (no compile in the thread); the call compiles, as without it
    assert child() == "[4.0, 22.0, 22.0] 0 1 1"
    # cached: loaded ahead, and the call finds it (no miss, no second signature), the same numbers
    assert child() == "[4.0, 22.0, 22.0] 1 1 0"
