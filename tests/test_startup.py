"""What a whole `vbcs run` pays besides its work: it imports only the numerical stack's floor
(vbcs_mb.speed.FLOOR) and loads its cached kernels without numba's compiler."""

import json
import subprocess
import sys

from conftest import ROOT

from vbcs_mb.speed import FLOOR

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
    # the recording's modules (rerun's side, the drawing) only with --rerun or a live view; the live
    # view's options, its hold time and its shared-memory ring are standard library only (--help needs them)
    light = ("vbcs_mb.record.recorder", "vbcs_mb.record.live", "vbcs_mb.record.style", "vbcs_mb.record.hold",
             "vbcs_mb.record.ring")
    assert not {m for m in run if m.startswith("vbcs_mb.record.") and m not in light}


LOADS = """
import hashlib, json, sys
from vbcs_mb import api
from vbcs_mb.engines import stepping
r = api.run("scenarios/case1.toml")
data = b"".join(r[n].tobytes() for n in sorted(r.channels))
print(json.dumps({"hits": sum(stepping.advance_central_difference.stats.cache_hits.values()),
                  "misses": sum(stepping.advance_central_difference.stats.cache_misses.values()),
                  "arrayobj": "numba.np.arrayobj" in sys.modules,
                  "sha": hashlib.sha256(data).hexdigest()}))
"""


def _loads(env=None) -> dict:
    import os

    p = subprocess.run([sys.executable, "-c", LOADS], cwd=ROOT, capture_output=True, text=True, check=True,
                       env={**os.environ, **(env or {})})
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_cached_kernels_load_lean_and_give_the_same_numbers():
    _loads()  # warm the cache (a no-op when it is; the suite compiles: conftest's VBCS_KERNELS)
    lean, full = _loads(), _loads({"VBCS_NUMBA_FULL_REFRESH": "1"})
    assert lean["hits"] >= 1 and lean["misses"] == 0
    # a lean load does not refresh the compiler: numba's array module (a compile's) stays unimported
    assert not lean["arrayobj"]
    assert lean["sha"] == full["sha"]  # the same machine code: the same numbers to the bit


# ---------------------------------------------------------------- the first run on a machine
def test_plain_python_kernels_give_the_compiled_numbers_to_the_bit():
    # the first small run on a machine steps through the kernels' own code as plain Python
    compiled, python = _loads({"VBCS_KERNELS": "compiled"}), _loads({"VBCS_KERNELS": "python"})
    assert compiled["hits"] >= 1 and python["hits"] == 0 and python["misses"] == 0  # nothing compiled or loaded
    assert python["sha"] == compiled["sha"]


def test_a_cold_cache_runs_a_small_run_in_python_and_compiles_in_the_background(monkeypatch):
    from vbcs_mb.engines import jit, warm
    from vbcs_mb.scenario.loader import load

    started = []
    monkeypatch.setattr(jit, "cold", lambda k: True)
    monkeypatch.setattr(warm, "in_background", lambda *a: started.append(a) or True)
    monkeypatch.delenv("VBCS_KERNELS", raising=False)
    case1, case2 = (load(ROOT / "scenarios" / f"{c}.toml").to_setup() for c in ("case1", "case2"))
    try:
        assert warm.first_run_in_python(case1, "central_difference", 0) and jit.python_mode()
        assert started == [("central_difference",)]
        # Case 2 in Python would take ~50 s: it compiles here instead (announcing each kernel)
        assert warm.python_seconds(case2) > warm.PYTHON_BUDGET > warm.python_seconds(case1)
        assert not warm.first_run_in_python(case2, "central_difference", 0) and not jit.python_mode()
    finally:
        jit.set_python_mode(False)


def test_warm_compiles_what_a_run_loads(tmp_path):
    # the background compile's crossing: every kernel of a central-difference run, with its types
    from vbcs_mb import warmup
    from vbcs_mb.engines import stepping

    from vbcs_mb.engines import banded, contact, coupling

    warmup.warm(("central_difference",))
    assert stepping.advance_central_difference.signatures
    # and the build's first step, which a run takes in plain Python: Newmark and the step-by-step calls use them
    for k in (coupling.contact_forces, stepping.fill_row, banded._matvec, banded._solve, contact.init):
        assert k.signatures, k.py_func.__name__


def test_a_runs_first_step_in_plain_python_is_the_compiled_one_to_the_bit():
    # the start (its residual, the contact law's start, the first row) runs once a run: plain Python there
    # (jit.plain_python) instead of loading five kernels, the same state and row as the compiled calls give
    from vbcs_mb.engines import jit, make_engine
    from vbcs_mb.scenario.loader import load

    setup = load(ROOT / "scenarios" / "case2.toml").to_setup()
    plain = make_engine("handcoded", setup)
    with jit.compiled_only():
        compiled = make_engine("handcoded", setup)
    for e in (plain, compiled):
        e.row0 = e.sample().copy()
    for name in ("u", "v", "a"):
        assert getattr(plain.state, name).tobytes() == getattr(compiled.state, name).tobytes()
    for name in ("w", "wd", "R", "row0"):
        assert getattr(plain, name).tobytes() == getattr(compiled, name).tobytes()
    assert not jit.python_mode() and plain.R.min() > 0  # the mode restored; every wheel loaded at the start


def test_warmup_writes_the_packages_bytecode_where_python_reads_it(tmp_path):
    # what pip does at install: then a fresh process reads the package's .pyc, also under PYTHONDONTWRITEBYTECODE
    import os

    env = {**os.environ, "PYTHONPYCACHEPREFIX": str(tmp_path / "pyc"), "PYTHONDONTWRITEBYTECODE": "1"}
    code = "from vbcs_mb import bytecode as b; print(b.bytecode_cached(), b.bytecode(), b.bytecode_cached())"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env, cwd=ROOT)
    assert p.stdout.split() == ["False", "True", "True"]
    assert list((tmp_path / "pyc").rglob("run.cpython-*.pyc"))


# ---------------------------------------------------------------- what a run's build and verification repeat
def test_the_contact_rules_drift_is_the_largest_over_every_position_and_contact():
    # the definition, formed for each mode n as (positions x contacts), against modes._drift's max over
    # contacts once per position: equal to the last bit where the factors are (tails >= 0), in any case to 1e-15
    import numpy as np
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from vbcs_mb.engines.modes import _drift

    @settings(max_examples=20, deadline=None)
    @given(st.integers(1, 12), st.integers(1, 6), st.integers(1, 9), st.integers(0, 2**32 - 1))
    def check(n_pos, n_contacts, n_modes, seed):
        rng = np.random.default_rng(seed)
        w, memory, k = (rng.random(n_contacts) * 10.0 ** rng.uniform(-3, 3, n_contacts) for _ in range(3))
        flex = rng.random((n_pos, n_modes)) * 10.0 ** rng.uniform(-12, -3)
        tail = np.cumsum(flex[:, ::-1], axis=1)[:, ::-1]
        total = tail[:, 0]
        direct = np.array([np.max(w[None, :] * memory[None, :] * k[None, :] * tail[:, n, None]
                                  / (2 * (1 + k[None, :] * total[:, None]) ** 1.5)) for n in range(n_modes)])
        np.testing.assert_allclose(_drift(w * memory * k, k, tail, total), direct, rtol=1e-15, atol=0)

    check()


def test_the_cut_off_rules_read_the_same_shapes_as_their_dense_definition():
    # modes._shapes keeps, per block, only the positions on it and forms the shapes as sparse products; the
    # definition: every position, the dense interpolation times each block's modes. The same cut-offs, on
    # bridges drawn over spans, mesh, continuity, gap and a stiff or soft wheel
    import math

    import numpy as np
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from vbcs_mb.bridge.fe import assemble
    from vbcs_mb.bridge.spec import BridgeSpec
    from vbcs_mb.engines import modes

    def dense(bridge):
        beam = assemble(bridge)
        M, K = beam.M.toarray(), beam.K.toarray()
        xs = np.concatenate([np.linspace(a, a + bridge.span_length, 4 * bridge.elements_per_span + 1)
                             for a in bridge.span_starts()])
        I, Imid = beam.interpolation(xs).toarray(), beam.interpolation(bridge.midspans()).toarray()
        for d in modes.blocks(beam):
            Kd, Md = np.ascontiguousarray(K[np.ix_(d, d)]), np.ascontiguousarray(M[np.ix_(d, d)])
            lam, phi = modes._span_modes(Kd.tobytes(), Md.tobytes(), len(d))
            yield lam, I[:, d] @ phi, (Imid[:, d] @ phi)[np.abs(Imid[:, d]).sum(axis=1) > 0]

    @settings(max_examples=12, deadline=None)
    @given(st.integers(1, 4), st.integers(4, 24), st.booleans(), st.sampled_from([0.01, 0.5]),
           st.sampled_from([1e-2, 2e-3, 5e-4]), st.sampled_from([1e6, 1e8]))
    def check(spans, ne, continuous, gap, share, k):
        bridge = BridgeSpec(spans, 25.0, 2303.0, 8.323e9, elements_per_span=ne, gap=gap, continuous=continuous)
        a = np.array([20.0 * k, 3.0 * k])  # w T k of two contacts
        for (lam, psi, pm), (lam0, psi0, pm0) in zip(modes._shapes(bridge), dense(bridge)):
            assert np.array_equal(lam, lam0)
            lam = np.maximum(lam, 1e-300)
            c, c0 = (np.abs(p).max(axis=0) * np.abs(q).max(axis=0) / lam for p, q in ((pm, psi), (pm0, psi0)))
            G, G0 = (np.abs((p / lam) @ q.T).max() for p, q in ((pm, psi), (pm0, psi0)))
            # each mode's share to round-off of the largest deflection (an even mode at midspan is round-off itself)
            np.testing.assert_allclose(G, G0, rtol=1e-12, atol=0)
            np.testing.assert_allclose(c, c0, rtol=1e-12, atol=1e-12 * G0)
            assert np.array_equal(np.flatnonzero(c > share * G), np.flatnonzero(c0 > share * G0))
            drifts = []
            for q in (psi, psi0):
                tail = np.cumsum((q**2 / lam)[:, ::-1], axis=1)[:, ::-1]
                drifts.append(modes._drift(a, np.array([k, k]), tail, tail[:, 0]))
            np.testing.assert_allclose(drifts[0], drifts[1], rtol=1e-12, atol=1e-12 * drifts[1].max())
            assert math.isfinite(G) and G > 0

    check()


def _on_drawn_bridges(body) -> None:
    """``body(bridge)`` on bridges drawn over spans, mesh, continuity and gap (hypothesis, 12 draws)."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from vbcs_mb.bridge.spec import BridgeSpec

    @settings(max_examples=12, deadline=None)
    @given(st.integers(1, 5), st.integers(2, 30), st.booleans(), st.sampled_from([0.01, 0.5]))
    def check(spans, ne, continuous, gap):
        body(BridgeSpec(spans, 25.0, 2303.0, 8.323e9, elements_per_span=ne, gap=gap, continuous=continuous))

    check()


def test_a_span_sliced_out_of_the_sparse_bridge_is_the_dense_blocks_to_the_bit():
    # modes._block slices a block of consecutive DOFs out of the sparse K, M and interpolation rows; the way it
    # replaced: dense K, M indexed by np.ix_ and I.tocsc()[:, d].tocsr(). The same bytes of K, M (so the same
    # eigh), the same stored entries in the same order (so the same products), on drawn bridges
    import numpy as np

    from vbcs_mb.bridge.fe import assemble
    from vbcs_mb.engines import modes

    def body(bridge):
        beam = assemble(bridge)
        ne = bridge.elements_per_span
        xs = np.linspace(-1.0, bridge.length + 1.0, 7 * ne + 3)
        I, Imid = beam.interpolation(xs), beam.interpolation(bridge.midspans())
        K, M = beam.K.toarray(), beam.M.toarray()
        for d in modes.blocks(beam):
            Kd, Md, J = modes._block(beam, I, Imid, d)
            assert Kd.tobytes() == np.ascontiguousarray(K[np.ix_(d, d)]).tobytes()
            assert Md.tobytes() == np.ascontiguousarray(M[np.ix_(d, d)]).tobytes()
            phi = np.random.default_rng(len(d)).standard_normal((len(d), 3))
            for a, X in zip(J, (I, Imid)):
                b = X.tocsc()[:, d].tocsr()
                assert [x.tolist() for x in (a.indptr, a.indices, a.data)] == [x.tolist() for x in (b.indptr, b.indices,
                                                                                                    b.data)]
                assert (a @ phi).tobytes() == (b @ phi).tobytes()

    _on_drawn_bridges(body)


def test_the_static_crawls_influence_lines_are_the_dense_bands_solve_to_the_bit():
    # analysis.midspan_influence reads K's band off the sparse diagonals (banded.band of a sparse matrix); the
    # way it replaced: banded.band of a dense copy. The same band, so the same Cholesky and G, on drawn bridges
    import numpy as np
    import scipy.linalg as sl

    from vbcs_mb.analysis import midspan_influence
    from vbcs_mb.bridge.fe import assemble
    from vbcs_mb.engines.banded import band

    def body(bridge):
        beam = assemble(bridge)
        B, Bd = band(beam.K), band(beam.K.toarray())
        assert [x.tobytes() for x in B] == [x.tobytes() for x in Bd]  # ab, the row and column reaches
        G = sl.cho_solve_banded((sl.cholesky_banded(Bd.ab, lower=True), True),
                                beam.interpolation(bridge.midspans()).toarray().T)
        G = np.vstack([G, np.zeros((1, G.shape[1]))])
        assert midspan_influence(bridge).tobytes() == G.tobytes() and midspan_influence(bridge).shape == G.shape

    _on_drawn_bridges(body)


def test_a_verified_run_without_a_recording_runs_each_step_once(monkeypatch, tmp_path):
    # the reported run is repeated only for a recorder (rerun, the live view); and its builds share the cut-off
    from vbcs_mb import api, run
    from vbcs_mb.engines import modes

    steps, cutoffs = [], []
    simulate, contact = run.simulate, modes._contact_hz.__wrapped__
    monkeypatch.setattr(run, "simulate", lambda eng, *a, **k: steps.append(eng.setup.dt) or simulate(eng, *a, **k))
    modes._needed_hz.forget()
    monkeypatch.setattr(modes, "_contact_hz", modes.by_identity(lambda *a: cutoffs.append(a) or contact(*a)))
    r = api.run(api.load(ROOT / "scenarios" / "case1.toml", ["run.t_end=0.3"]), out=tmp_path / "out")
    v = r.summary["verification"]
    assert v["status"] == "verified" and steps == v["steps"] and len(steps) >= 2
    assert len(cutoffs) == 1


def test_progress_lines_show_on_a_terminal_and_never_with_quiet(monkeypatch, capsys):
    import sys

    from vbcs_mb.cli import main
    from vbcs_mb.engines import jit

    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    monkeypatch.setenv("VBCS_PROGRESS", "")
    jit.notice("vbcs: compiling")
    assert capsys.readouterr().err == "vbcs: compiling\n"
    assert main(["keys", "--quiet"]) == 0  # --quiet silences the library's lines too, on a terminal
    capsys.readouterr()
    jit.notice("vbcs: compiling")
    assert capsys.readouterr().err == ""


def test_warmup_says_its_usage_and_refuses_an_unknown_integrator_in_one_line(capsys):
    from vbcs_mb import warmup

    assert warmup.main(["--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: python -m vbcs_mb.warmup [INTEGRATOR ...]  (of "
                                              "central_difference, cr, newmark;")
    assert warmup.main(["central_difference", "rk4"]) == 2
    assert capsys.readouterr().err == ("vbcs_mb.warmup: unknown integrator 'rk4': expected one of "
                                       "central_difference, cr, newmark\n")


def test_the_bench_times_the_command_a_user_types(tmp_path, monkeypatch):
    """`vbcs bench` times the console script pip put beside the interpreter, and `python -m vbcs_mb.cli`
    only where there is none."""
    from pathlib import Path

    from vbcs_mb import speed

    here = Path(sys.executable).parent
    if (here / "vbcs").is_file():  # an installed package (CI's fresh venv)
        assert speed.vbcs_command() == [str(here / "vbcs")]
        p = subprocess.run([*speed.vbcs_command(), "run", "--help"], capture_output=True, text=True)
        assert p.returncode == 0 and "usage: vbcs run" in p.stdout
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python3"))
    assert speed.vbcs_command() == [str(tmp_path / "python3"), "-m", "vbcs_mb.cli"]
    (tmp_path / "vbcs").write_text("#!/bin/sh\n")
    assert speed.vbcs_command() == [str(tmp_path / "vbcs")]
