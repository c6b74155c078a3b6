"""The compiled time loop: engine.advance and the run loop's block path give exactly the rows of
step-by-step stepping, stop at the same step when the guard trips, and the compiled kernels'
cache is stamped with every source file compiled into them."""

import numpy as np
import pytest
from conftest import Smooth, defaults, run_engine

from vbcs_mb.bridge.spec import BridgeSpec
from vbcs_mb.engines import make_engine
from vbcs_mb.errors import DivergedError
from vbcs_mb.roughness import make_profile
from vbcs_mb.run import simulate
from vbcs_mb.setup import Setup


def train_setup(integrator="central_difference", profile=None, t_end=None, cutoff="auto"):
    p, build = defaults("train")
    p["cars"] = 2
    v = build(p)
    b = BridgeSpec(2, 25.0, 2303.0, 8.323e9, damping_ratio=0.02, elements_per_span=20)
    speed = 160 / 3.6
    opts = {"handcoded": {"integrator": integrator, "modal_cutoff_hz": cutoff}}
    return Setup(v, b, speed, 1e-3, t_end or (b.length + v.length) / speed, profile or Smooth(), opts)


def rows_by_advance(engine, blocks=(7, 500, 1, 64)):
    n = engine.setup.n_steps
    out = np.empty((n, 1 + len(engine.channel_names)))
    k, i = 0, 0
    while k < n:
        m = min(blocks[i % len(blocks)], n - k)
        engine.advance(m, out[k:k + m])
        k, i = k + m, i + 1
    return out


@pytest.mark.parametrize("integrator", ["central_difference", "cr", "newmark"])
def test_advance_gives_the_rows_of_step_by_step_bit_for_bit(integrator):
    # exact equality, not a tolerance: both paths run the same compiled step (newmark: the same Python)
    rough = make_profile("A", seed=3)
    s = train_setup(integrator, rough, t_end=0.6)
    ref = run_engine(make_engine("handcoded", s))
    e = make_engine("handcoded", s)
    rows = rows_by_advance(e)
    names = ["t"] + list(e.channel_names)
    for i, name in enumerate(names):
        assert np.array_equal(rows[:, i], ref[name][1:]), name
    e2 = make_engine("handcoded", s)
    for _ in range(s.n_steps):
        e2.step()
    assert np.array_equal(e.state.u, e2.state.u) and np.array_equal(e.state.v, e2.state.v)
    assert e.t == e2.t == s.n_steps * s.dt


@pytest.mark.parametrize("integrator", ["central_difference", "cr"])
def test_the_row_a_step_samples_is_its_sample_and_a_force_set_after_it_shows_at_once(integrator):
    # step() samples its row in the same compiled call; sample() returns it unless the engine changed since:
    # contact forces set after the step (the hybrid loop's) show in the force channels at once, nothing else
    s = train_setup(integrator, make_profile("A", seed=2), t_end=0.05)
    e, ref = make_engine("handcoded", s), make_engine("handcoded", s)
    rows = rows_by_advance(ref)
    for k in range(20):
        e.step()
        assert np.array_equal(e.sample(), rows[k, 1:]) and e.t == rows[k, 0]
    names = list(e.channel_names)
    force = [i for i, n in enumerate(names) if n.endswith(".force")]
    other = [i for i in range(len(names)) if i not in force]
    before = e.sample().copy()
    f = np.linspace(1e3, 2e3, len(force))
    e.set_contact_forces(f)
    after = e.sample()
    assert np.array_equal(after[force], before[force] + f) and np.array_equal(after[force], e.contact_forces())
    assert np.array_equal(after[other], before[other])


def test_the_compiled_step_is_the_python_integrator():
    # the kernel repeats CentralDifference.step's arithmetic, its products reordered (compressed rows, the small
    # blocks' inverse: tests/test_blocks.py): the same numbers up to rounding
    s = train_setup(profile=make_profile("B", seed=1), t_end=0.3)
    e = make_engine("handcoded", s)
    py = make_engine("handcoded", s)
    py._method = None  # step through integrators.CentralDifference and the engine's force function
    for _ in range(s.n_steps):
        e.step()
        py.step()
    for x, y in ((e.state.u, py.state.u), (e.state.a, py.state.a), (e.sample(), py.sample())):
        assert np.max(np.abs(x - y)) <= 1e-12 * np.max(np.abs(y))


@pytest.mark.parametrize("integrator", ["central_difference", "cr"])
def test_the_one_call_step_and_prediction_are_the_python_integrator_with_carriage_forces(integrator):
    # step() and predict_contacts() are one compiled call of one packed argument (engines/stepcall.py); they repeat
    # the integrator's step and predict and the engine's force function in their order: the same numbers to the last
    # bit (central differences: up to rounding, its products reordered, tests/test_blocks.py), with contact and
    # carriage forces switched on and off between steps (a shared buffer and flag in the pack)
    def same(x, y):
        if integrator == "cr":
            return np.array_equal(x, y)
        return np.max(np.abs(x - y), initial=0.0) <= 1e-12 * np.max(np.abs(y), initial=0.0)

    s = train_setup(integrator, make_profile("A", seed=4), t_end=0.06)
    e, py = make_engine("handcoded", s), make_engine("handcoded", s)
    py._method = None  # the Python integrator and force function
    for k in range(s.n_steps):
        w, wd = e.predict_contacts()
        pw, pwd = py.predict_contacts()
        assert same(w, pw) and same(wd, pwd), k
        f = np.linspace(1.0, 2.0, e.w.size) * 100.0 * k
        car = [0.0, 5e3 * (k % 3)] if k % 7 else [0.0, 0.0]  # the leader's own is ignored; off every 7th step
        for eng in (e, py):
            eng.set_contact_forces(f)
            eng.set_car_forces(car)
            eng.step()
        assert e._ctl[0] == (k % 7 != 0 and k % 3 != 0)
        assert same(e.sample(), py.sample()), k
    assert same(e.state.u, py.state.u) and same(e.state.v, py.state.v)


def test_step_by_step_in_plain_python_is_the_compiled_step(monkeypatch):
    # the first run after an install steps through the kernels as plain Python: step() then calls the plain
    # loop one step at a time (no pack), predict_contacts the Python predictor; the same numbers to the bit
    from vbcs_mb.engines import jit

    s = train_setup(profile=make_profile("A", seed=5), t_end=0.02)
    e = make_engine("handcoded", s)
    monkeypatch.setenv("VBCS_KERNELS", "python")
    try:
        py = make_engine("handcoded", s)
    finally:
        jit.set_python_mode(False)
    assert py.python and not e.python
    for k in range(s.n_steps):
        assert all(np.array_equal(a, b) for a, b in zip(e.predict_contacts(), py.predict_contacts())), k
        e.step()
        py.step()
        assert np.array_equal(e.sample(), py.sample()), k
    assert py._pack is None and e._pack is not None


def test_run_loop_block_path_equals_step_path():
    s = train_setup(t_end=1.0)
    fast = simulate(make_engine("handcoded", s))
    slow = simulate(make_engine("handcoded", s), on_step=lambda engine, k: None)  # a hook: step by step
    assert fast.summary["status"] == slow.summary["status"] == "complete"
    for name in slow.channels:
        assert np.array_equal(fast[name], slow[name]), name
    drop = ("timing",)
    assert {k: v for k, v in fast.summary.items() if k not in drop} == \
        {k: v for k, v in slow.summary.items() if k not in drop}


class Blows:
    """A profile that is smooth, then not a number from x = 3 m: the run must stop there."""

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return np.where(x < 3.0, 0.0, np.nan)

    def slope(self, x):
        return self(x)

    def bound(self):
        return 0.0


def test_divergence_stops_both_paths_at_the_same_row_with_the_same_message():
    s = train_setup(profile=Blows(), t_end=0.5)
    results = []
    for hook in (None, lambda engine, k: None):
        with pytest.raises(DivergedError) as err:
            simulate(make_engine("handcoded", s), on_step=hook)
        results.append(err.value)
    fast, slow = (e.result for e in results)
    assert str(results[0]) == str(results[1])
    assert "not finite" in str(results[0]) and "roughness profile is not finite" in str(results[0])
    assert fast.summary["status"] == slow.summary["status"] == "diverged"
    assert fast.summary["steps"] == slow.summary["steps"] > 0
    for name in slow.channels:
        assert np.array_equal(fast[name], slow[name], equal_nan=True), name


def test_advance_reports_the_good_rows_of_a_failed_block():
    s = train_setup(profile=Blows(), t_end=0.5)
    e = make_engine("handcoded", s)
    out = np.empty((s.n_steps, 1 + len(e.channel_names)))
    with pytest.raises(DivergedError) as err:
        e.advance(s.n_steps, out)
    good = err.value.steps
    assert e.k == good + 1 and e.k % 32 == 0  # the engine's own check runs every 32 steps
    assert out[good - 1, 0] == good * s.dt  # the last good row is the step before
    assert not np.isfinite(e.sample()).all()  # the state is the failing step's


def test_identical_spans_share_one_eigen_solution():
    from vbcs_mb.engines.handcoded import _span_modes

    s = train_setup()
    before = _span_modes.cache_info()
    make_engine("handcoded", s)
    after = _span_modes.cache_info()
    assert after.hits - before.hits >= 1  # two identical separate spans: the second is a hit


# ---------------------------------------------------------------- the compiled kernels' cache
def test_kernel_cache_stamp_includes_the_digest_of_every_kernel_source():
    from vbcs_mb.engines import jit, stepping

    assert jit.install()
    stamp = stepping.advance_central_difference._cache._impl.locator.get_source_stamp()
    assert jit.digest() in stamp


def test_every_kernel_called_across_files_is_in_the_digest():
    # a kernel compiled into another file's kernel must be in SOURCES, or its edits go unseen (numba tracks only the changes of its own file)
    import importlib
    from pathlib import Path

    from numba.core.registry import CPUDispatcher

    from vbcs_mb.engines import jit

    sources = {(jit.PACKAGE / s).resolve() for s in jit.SOURCES}
    for mod in ("vbcs_mb.engines.stepping", "vbcs_mb.engines.stepcall", "vbcs_mb.engines.coupling",
                "vbcs_mb.engines.banded", "vbcs_mb.engines.contact", "vbcs_mb.engines.exudyn_exchange", "vbcs_mb.filters", "vbcs_mb.csvtext"):
        m = importlib.import_module(mod)
        here = Path(m.__file__).resolve()
        for name, obj in vars(m).items():
            if isinstance(obj, CPUDispatcher):
                f = Path(obj.py_func.__code__.co_filename).resolve()
                if f != here:
                    assert f in sources, f"{mod}.{name} compiles code of {f}, which is not in jit.SOURCES"


def test_digest_follows_the_contents(tmp_path):
    from vbcs_mb.engines import jit

    (tmp_path / "a.py").write_text("x = 1\n")
    d1 = jit.digest(tmp_path, ("a.py",))
    (tmp_path / "a.py").write_text("x = 2\n")
    jit.digest.cache_clear()
    assert jit.digest(tmp_path, ("a.py",)) != d1


def test_kernel_falls_back_to_an_uncached_compile_where_nothing_is_writable(monkeypatch):
    from numba.core.caching import NullCache
    from numba.core.dispatcher import Dispatcher

    from vbcs_mb.engines import jit

    def no_locator(self):
        raise RuntimeError("cannot cache function 'f': no locator available for file 'f.py'")

    monkeypatch.setattr(Dispatcher, "enable_caching", no_locator)
    f = jit.kernel(lambda x: 2 * x)
    assert f(21) == 42  # compiled in memory: the cache, set up at the first compile, is numba's null cache
    assert isinstance(f._cache, NullCache)
