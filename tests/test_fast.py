"""The fast path of sweeps: exact modal oscillators for moving-force crossings (vbcs_mb/sweep/modal.py, fast.py).

What is checked, from the bottom up:

1. the step recurrence is the exact response to a force linear within each step (against
   an ODE solver, any damping, under-, critically and over-damped);
2. its inputs are the hand-coded engine's: the same modes, damping, midspan rows, modal
   forces of the moving axles (to round-off) and quasi-static reference (the static crawl
   of vbcs_mb.analysis);
3. its answers converge at second order in dt (the engine's central differences converge
   too, but with a larger constant: that difference is the engine's integration error);
4. it agrees with ``vbcs run --engine handcoded`` to 0.1 % on every sweep metric, on
   set-ups drawn at random (spans 1-3, separate and continuous, damping 0-4 %, HSLM trains
   and random axle sets; hypothesis, fixed seed).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vbcs_mb.analysis import quasi_static_midspan
from vbcs_mb.engines import make_engine
from vbcs_mb.provenance import Provenance
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load_text
from vbcs_mb.sweep.fast import Bridges, axle_forces, crossing, series
from vbcs_mb.sweep.modal import advance, foh
from vbcs_mb.vehicle.hslm import TRAINS, axles

EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "6"))
SETTINGS = dict(deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


# --------------------------------------------------------------------------- 1. the recurrence
@settings(max_examples=3 * EXAMPLES, **SETTINGS)
@given(f_hz=st.floats(0.5, 300.0), zeta=st.sampled_from([0.0, 0.01, 0.3, 1.0, 2.5]),
       dt=st.floats(1e-4, 2e-3), seed=st.integers(0, 2**31))
def test_recurrence_is_the_exact_response_to_a_piecewise_linear_force(f_hz, zeta, dt, seed):
    from scipy.integrate import solve_ivp

    w = 2 * np.pi * f_hz
    k, c = np.array([w * w]), np.array([2 * zeta * w])
    f = np.random.default_rng(seed).normal(size=(1, 41)) * w * w  # O(1) displacements
    f[0, 0] = 0.0
    q, qd = advance(*foh(k, c, dt), f)
    y, ref = np.zeros(2), np.zeros((2, 41))
    for i in range(40):  # the ODE under the force linear in [t_i, t_i+1], one smooth piece at a time
        slope = (f[0, i + 1] - f[0, i]) / dt

        def rhs(s, z, i=i, slope=slope):
            return [z[1], f[0, i] + slope * s - c[0] * z[1] - k[0] * z[0]]

        y = solve_ivp(rhs, (0.0, dt), y, method="DOP853", rtol=1e-13, atol=1e-16).y[:, -1]
        ref[:, i + 1] = y
    # 1e-9 of the peak: the ODE solver's tolerance accumulated over 40 pieces, far below any step error
    assert np.max(np.abs(q[0] - ref[0])) <= 1e-9 * np.max(np.abs(ref[0]))
    assert np.max(np.abs(qd[0] - ref[1])) <= 1e-9 * np.max(np.abs(ref[1]))


# --------------------------------------------------------------------------- set-ups
def scenario_text(spans, length, f1, zeta, ne, continuous, loads, positions, speed, dt=0.001, cutoff="auto",
                  integrator="central_difference"):
    """A moving-force scenario (the hand-coded engine's cut-off and integrator in its [handcoded] section)."""
    m = 1.0e4
    EI = (2 * np.pi * f1) ** 2 * m / (np.pi / length) ** 4  # first simply supported frequency f1
    cut = '"auto"' if cutoff == "auto" else repr(float(cutoff))
    return (f"[bridge]\nspans = {spans}\nspan_length = {length!r}\nmass_per_length = {m!r}\nEI = {EI!r}\n"
            f"damping_ratio = {zeta!r}\nelements_per_span = {ne}\ncontinuous = {str(continuous).lower()}\n"
            f"[vehicle]\nmodel = \"moving_force\"\nloads = {list(map(float, loads))}\n"
            f"positions = {list(map(float, positions))}\n[run]\nspeed_kmh = {speed!r}\ndt = {dt!r}\n"
            f"[handcoded]\nmodal_cutoff_hz = {cut}\nintegrator = \"{integrator}\"\n")


@st.composite
def setups(draw, hslm_min_speed=150.0, min_zeta=0.0):
    """A bridge (spans 1-3, separate or continuous, damping min_zeta-4 %) and an HSLM train or random axles."""
    spans = draw(st.integers(1, 3))
    zeta = draw(st.floats(min_zeta, 0.04)) if min_zeta else draw(st.sampled_from([0.0, draw(st.floats(1e-4, 0.04))]))
    bridge = dict(spans=spans, length=draw(st.floats(10.0, 40.0)), f1=draw(st.floats(2.5, 12.0)), zeta=zeta,
                  ne=draw(st.integers(6, 16)), continuous=spans > 1 and draw(st.booleans()))
    if draw(st.booleans()):
        name = draw(st.sampled_from(sorted(TRAINS)))
        loads, positions = axles(name)
        speed = draw(st.floats(hslm_min_speed, 420.0))
    else:
        n = draw(st.integers(1, 12))
        loads = draw(st.lists(st.floats(5e4, 2.5e5), min_size=n, max_size=n))
        gaps = draw(st.lists(st.floats(1.5, 20.0), min_size=n - 1, max_size=n - 1))
        positions = list(-np.concatenate([[0.0], np.cumsum(gaps)]))
        speed = draw(st.floats(60.0, 420.0))
        name = f"{n} axles"
    return dict(bridge, vehicle=name, loads=loads, positions=positions, speed=speed)


def load_setup(case, **kw):
    args = {k: v for k, v in {**case, **kw}.items() if k != "vehicle"}
    return load_text(scenario_text(**args), Path(tempfile.gettempdir()) / "fast-test.toml")


def brief(case) -> dict:
    return {k: v for k, v in case.items() if k not in ("loads", "positions")}


# --------------------------------------------------------------------------- 2. the engine's inputs
@settings(max_examples=EXAMPLES, **SETTINGS)
@given(case=setups(hslm_min_speed=60.0))
def test_modes_damping_and_modal_forces_are_the_engines(case):
    setup = load_setup(case, integrator="newmark").to_setup()  # any integrator: only its inputs are compared
    eng = make_engine("handcoded", setup)
    mb = Bridges()(setup)
    assert np.array_equal(mb.k, np.diag(eng.basis.K)) and np.array_equal(mb.c, np.diag(eng.basis.C))
    # the midspan rows the engine samples (round-off: the same product, summed in another order)
    assert np.allclose(mb.mid, eng._mid, rtol=0, atol=1e-14 * np.max(np.abs(eng._mid)))
    P, x0 = axle_forces(setup)
    f, _ = mb.loads(P, x0, setup.speed, setup.n_steps)
    out = np.empty(eng.n)
    for k in np.linspace(0, setup.n_steps, 25).astype(int):
        eng._force(k * setup.dt, np.zeros(eng.n), np.zeros(eng.n), out)
        # round-off only: Hermite cubes as xi**3 (numpy) against xi*xi*xi (the engine's kernel)
        assert np.allclose(f[:, k], out[: eng.nb], rtol=1e-12, atol=1e-12 * np.max(np.abs(out)) + 1e-300)


@settings(max_examples=EXAMPLES, **SETTINGS)
@given(case=setups(hslm_min_speed=60.0))
def test_quasi_static_reference_is_the_static_crawl(case):
    setup = load_setup(case).to_setup()
    data = series(setup)
    qs = quasi_static_midspan(setup.vehicle, setup.bridge, setup.speed, data["t"])
    for j in range(setup.bridge.spans):
        fast = data[f"span{j + 1}.mid.quasi_static"]
        # reciprocity (K^-1 I_mid^T sampled at the axles) against the assembled crawl: round-off
        assert np.allclose(fast, qs[:, j], rtol=0, atol=1e-12 * np.max(np.abs(qs)))


# --------------------------------------------------------------------------- 3. convergence
HSLM_SPAN = dict(spans=1, length=20.0, f1=4.06, zeta=0.01, ne=20, continuous=False)


@pytest.mark.parametrize("speed", [263.0, 400.0])
def test_second_order_convergence_in_dt(speed):
    """HSLM-A1 on the 20 m span of scenarios/hslm_a1.toml (at its first resonance, 263 km/h, and off
    it), modes fixed at 250 Hz: the RMS error of the midspan displacement and of its 30 Hz deck
    acceleration against dt / 16, at the common instants, falls 4x per halving of dt (observed orders
    1.83-2.27), and is below 0.1 % at the scenario's own 1 ms; so are the DAF and the deck
    acceleration peak."""
    from vbcs_mb.analysis import lowpass

    loads, positions = axles("A1")
    case = dict(HSLM_SPAN, loads=loads, positions=positions, speed=speed)
    dts = [1e-3, 5e-4, 2.5e-4]
    fine = dts[-1] / 16
    ref_setup = load_setup(case, dt=fine, cutoff=250).to_setup()
    ref = series(ref_setup)
    for ch in ("span1.mid.disp", "span1.mid.acc"):
        err = []
        for dt in dts:
            d = series(load_setup(case, dt=dt, cutoff=250).to_setup())
            y = ref[ch][:: int(round(dt / fine))]
            n = min(len(y), len(d[ch]))
            x, y = d[ch][:n], y[:n]
            if ch.endswith(".acc"):
                x, y = lowpass(x, dt), lowpass(y, dt)
            err.append(float(np.sqrt(np.mean((x - y) ** 2) / np.mean(y**2))))
        orders = np.log2(np.array(err[:-1]) / np.array(err[1:]))
        assert np.all((orders > 1.7) & (orders < 2.4)), (ch, err, orders)
        assert err[0] < 1e-3, (ch, err)
    coarse, exact = crossing(load_setup(case, cutoff=250).to_setup()), crossing(ref_setup)
    for m in ("daf", "max_deck_acceleration_30hz"):
        assert abs(coarse[m] / exact[m] - 1) < 1e-3, (m, coarse[m], exact[m])


# --------------------------------------------------------------------------- 4. against the general engine
METRICS = ("daf", "max_deck_acceleration_30hz", "min_contact_force_ratio")


def engine_summary(s):
    return simulate(make_engine("handcoded", s.to_setup()), tempfile.mkdtemp(prefix="vbcs-fast-"),
                    Provenance.of(s)).summary


def agreement(fast, eng) -> dict:
    out = {m: fast[m] / eng[m] - 1 for m in METRICS}
    for k, v in eng["peaks"].items():
        if k.startswith("span") and k.endswith(".disp"):
            out[k] = fast["peaks"][k] / v - 1
    for k, v in eng["quasi_static_peak"].items():
        out["quasi_static." + k] = fast["quasi_static_peak"][k] / v - 1
    return out


@settings(max_examples=EXAMPLES, **SETTINGS)
@given(case=setups(min_zeta=0.005))
def test_fast_path_agrees_with_the_general_engine(case):
    """Every sweep metric within 0.1 %: DAF, 30 Hz deck acceleration, contact-force ratio, peak midspan
    displacement per span (and the quasi-static peak under the DAF), damping 0.5-4 % (the range of
    EN 1991-2 Table 6.6; undamped: the next test).

    Both at dt = 0.25 ms with the modes of a 1 ms run (cut-off 250 Hz), where central differences
    are converged to better than 0.1 % on these metrics (at 1 ms they are not: up to 0.8 % on the
    deck acceleration and 0.3 % on the DAF in such draws, the engine's integration error;
    test_second_order_convergence_in_dt shows the fast path's own). The unfiltered acceleration peak is left out:
    it is set by the modes at the cut-off, which central differences do not resolve (on an undamped
    continuous deck it moved from 3.85 to 7.81 to 5.16 m/s^2 as dt went 1, 0.25, 0.0625 ms, while
    the exact path gave 4.88, 5.02, 5.03); so, to a lesser degree, is the velocity peak (not a sweep
    metric; 0.1 % apart on a single force over an undamped 10 m span)."""
    s = load_setup(case, dt=2.5e-4, cutoff=250)
    fast, eng = crossing(s.to_setup()), engine_summary(s)
    bad = {k: f"{v:+.1e}" for k, v in agreement(fast, eng).items() if not abs(v) <= 1e-3}
    assert not bad, (brief(case), bad)


def test_undamped_the_engine_converges_to_the_fast_path():
    """Without damping the higher modes' free vibration accumulates over a long train, and the phase
    error of central differences in them with it (mode 3 of this 10 m span, 54 Hz, runs about 270
    cycles: 0.5 rad at 0.25 ms). The engine's difference to the (converged) fast path falls with dt:
    8.7e-4 and 4.4e-4 of the DAF at 0.25 and 0.125 ms here (HSLM-A2, 280 km/h)."""
    loads, positions = axles("A2")
    case = dict(spans=1, length=10.0, f1=6.0, zeta=0.0, ne=6, continuous=False, loads=loads, positions=positions,
                speed=280.0)
    ref = crossing(load_setup(case, dt=6.25e-5, cutoff=250).to_setup())["daf"]
    gaps = []
    for dt in (2.5e-4, 1.25e-4):
        s = load_setup(case, dt=dt, cutoff=250)
        fast, eng = crossing(s.to_setup())["daf"], engine_summary(s)["daf"]
        assert abs(fast / ref - 1) < 1e-5  # the fast path is converged at both steps
        gaps.append(abs(eng / fast - 1))
    assert gaps[1] < 0.6 * gaps[0] and gaps[0] < 3e-3, gaps


def test_hslm_scenario_agrees_with_the_general_engine_at_its_own_step():
    """scenarios/hslm_a1.toml as shipped (dt = 1 ms, auto cut-off), A1 at resonance and two trains off it:
    within 0.1 % on the DAF and displacement, 0.5 % on the deck acceleration (the engine's step error)."""
    from vbcs_mb.scenario.loader import load

    root = Path(__file__).resolve().parents[1]
    for train, v in (("A1", 263.0), ("A4", 400.0), ("A9", 160.0)):
        s = load(root / "scenarios" / "hslm_a1.toml", [f'vehicle.train="{train}"', f"run.speed_kmh={v}"])
        a = agreement(crossing(s.to_setup()), engine_summary(s))
        assert abs(a["daf"]) < 1e-3 and abs(a["span1.mid.disp"]) < 1e-3, (train, a)
        assert abs(a["max_deck_acceleration_30hz"]) < 5e-3, (train, a)
