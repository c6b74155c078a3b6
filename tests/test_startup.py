"""What a whole `vbcs run` pays besides its work: it imports only the numerical stack's floor
(vbcs_mb.bench.FLOOR) and loads its cached kernels without numba's compiler."""

import json
import subprocess
import sys

from conftest import ROOT

from vbcs_mb.bench import FLOOR

MODULES = "import json, sys; print(json.dumps(sorted(sys.modules)))"


def _modules(code: str, cwd) -> set:
    p = subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, check=True)
    return set(json.loads(p.stdout.strip().splitlines()[-1]))


def _third_party(names) -> set:
    """Top-level packages outside the standard library and this package (and import machinery)."""
    tops = {n.split(".")[0] for n in names}
    return {t for t in tops if t not in sys.stdlib_module_names and t != "vbcs_mb" and not t.startswith("_")
            and not t.startswith("__editable__")}


def test_a_run_imports_nothing_beyond_the_floor(tmp_path):
    run = _modules("import sys; from vbcs_mb.cli import main; "
                   f"main(['run', 'scenarios/case1.toml', '--out', {str(tmp_path / 'out')!r}]); " + MODULES, ROOT)
    floor = _modules(f"import {', '.join(FLOOR)}; " + MODULES, ROOT)
    extra = _third_party(run) - _third_party(floor)
    assert not extra, f"`vbcs run` imports {sorted(extra)} beyond the floor {FLOOR}: import them where they are used"
    # the recording's modules (rerun's side, the drawing) only with --rerun or a live view
    assert not {m for m in run if m.startswith("vbcs_mb.record.") and m != "vbcs_mb.record.recorder"
                and m not in ("vbcs_mb.record.live", "vbcs_mb.record.style")}


LOADS = """
import hashlib, json, sys
from vbcs_mb import api
from vbcs_mb.engines import stepping
r = api.run("scenarios/case1.toml")
data = b"".join(r[n].tobytes() for n in sorted(r.channels))
print(json.dumps({"hits": sum(stepping.advance.stats.cache_hits.values()),
                  "misses": sum(stepping.advance.stats.cache_misses.values()),
                  "arrayobj": "numba.np.arrayobj" in sys.modules,
                  "sha": hashlib.sha256(data).hexdigest()}))
"""


def _loads(env=None) -> dict:
    import os

    p = subprocess.run([sys.executable, "-c", LOADS], cwd=ROOT, capture_output=True, text=True, check=True,
                       env={**os.environ, **(env or {})})
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_cached_kernels_load_lean_and_give_the_same_numbers():
    _loads()  # warm the cache (a no-op when it is)
    lean, full = _loads(), _loads({"VBCS_NUMBA_FULL_REFRESH": "1"})
    assert lean["hits"] >= 1 and lean["misses"] == 0
    # a lean load does not refresh the compiler: numba's array module (a compile's) stays unimported
    assert not lean["arrayobj"]
    assert lean["sha"] == full["sha"]  # the same machine code: the same numbers to the bit
