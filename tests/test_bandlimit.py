"""Band-limited compensation: commands a lab actuator can follow.

The frequency response of the band-limited inverse against the exact discrete actuator,
the l1 bound on peak amplification, and, over roughness classes A-D, seeds, speeds and
tabulated profiles, the peak command rate, acceleration and stroke of each compensator
driven by the targets of a Case 1 crossing computed by the numerical engine.
"""

import re
import doctest
import os

import numpy as np
import pytest
from conftest import ROOT, hybrid, run_engine
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import signal

from vbcs_mb.engines import make_engine
from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid import bandlimit
from vbcs_mb.hybrid.bandlimit import BandLimited
from vbcs_mb.hybrid.compensators import Adaptive, Inverse, Polynomial
from vbcs_mb.hybrid.control import make_compensator
from vbcs_mb.hybrid.demand import peaks, track_demand
from vbcs_mb.hybrid.lab.actuator import ActuatorModel
from vbcs_mb.hybrid.link import limits
from vbcs_mb.output import read_timeseries
from vbcs_mb.roughness import make_profile
from vbcs_mb.scenario.loader import load
from vbcs_mb.scenario.schema import SECTIONS

XI, W, TAU, DT = 1.5, 210.0, 0.5e-3, 1e-3  # the paper's actuator, 1 kHz loop
BAND = SECTIONS["hybrid"]["compensation_band_hz"].default  # 6 Hz
V_LIM = SECTIONS["hybrid"]["velocity_limit"].default  # 1 m/s
A_LIM = SECTIONS["hybrid"]["acceleration_limit"].default  # 250 m/s^2
EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "8"))
CASE1, CASE2 = ROOT / "scenarios/case1.toml", ROOT / "scenarios/case2.toml"


def test_doctests_pass():
    for module in (bandlimit, limits):
        result = doctest.testmod(module)
        assert result.failed == 0 and result.attempted > 0


def test_envelope_defaults_describe_a_lab_actuator():
    # docs/actuators.md: +-0.1 m about the start, 1 m/s (servo-valve flow / piston area),
    # 250 m/s^2 (1 m/s reached in the 4 ms 0-100 % step time of a two-stage servo-valve)
    assert (SECTIONS["hybrid"]["stroke_limit"].default, V_LIM, A_LIM) == (0.1, 1.0, 250.0)
    assert SECTIONS["hybrid"]["acceleration_limit"].unit == "m/s^2"


# ------------------------------------------------------- frequency domain

def discrete_actuator(f, xi=XI, w=W, tau=TAU, dt=DT):
    """achieved / command of the exact discrete ActuatorModel at f (Hz), in the loop's timing
    (step k holds command k and returns the displacement at t_{k+1}): z C (zI - Phi)^-1 (G1 z^-d-1 + G2 z^-d)."""
    act = ActuatorModel(xi, w, tau, dt, 1)
    out = []
    for z in np.exp(2j * np.pi * np.atleast_1d(f) * dt):
        g = np.linalg.solve(z * np.eye(2) - act.Phi, act.G1 * z ** (-act.d - 1) + act.G2 * z ** (-act.d))
        out.append(z * g[0])
    return np.array(out)


@pytest.mark.parametrize("xi, w, tau", [(XI, W, TAU), (1.5, 210.0, 2.3e-3), (0.8, 300.0, 1e-3), (2.0, 150.0, 0.0)])
@pytest.mark.parametrize("band", [4.0, 6.0, 8.0])
def test_band_limited_inverse_inverts_inside_the_band_and_is_bounded_outside(xi, w, tau, band):
    bl = BandLimited(Inverse(xi, w, tau, DT).response, DT, band)
    f_in = np.linspace(0.0, band, 241)
    track = bl.response(f_in) * discrete_actuator(f_in, xi, w, tau)
    # inside the band the command is 1/T: |H T - 1| measured 0.016-0.097 over these actuators and bands
    # (the least-squares fit of 3 taps; 0.054 for the paper's at 6 Hz). 0.12 bounds it, 0.06 at the paper's
    # actuator; the ideal inverse's own error against the discrete actuator (the hold read as a dt/2 lead)
    # is 6e-5 here
    assert np.max(np.abs(track - 1)) < (0.06 if (xi, w, tau, band) == (XI, W, TAU, 6.0) else 0.12)
    # so its gain is 1/|T| to within that: |H| |T| - 1 measured within +-0.094
    assert np.all(np.abs(np.abs(track) - 1) < 0.12)
    # outside the band it is bounded: |H| peaks near the low-pass corner (3.3 bands) at 1.7-7.6 (3.68 at
    # 20 Hz for the paper's at 6 Hz), where the exact inverse grows without bound (8.4 at 79 Hz, 59 at
    # 250 Hz for the paper's); from 8 bands on (measured crossover 4.6-7.9 bands) it is below the exact one,
    # and at the Nyquist frequency (the low-pass' zero) the command is the target itself
    f_out = np.linspace(band, 0.5 / DT, 4000)
    H = bl.response(f_out)
    assert np.abs(H).max() < 8.5
    exact = np.abs(Inverse(xi, w, tau, DT).response(f_out))
    assert np.all(np.abs(H[f_out > 8 * band]) < exact[f_out > 8 * band])
    assert abs(H[-1] - 1) < 1e-9
    # the price of the lead in the band (Bode): above it, around the bump, it tracks worse than no compensation,
    # by at most 1.8-2.2x (measured; worst just above the low-pass corner)
    T_out = discrete_actuator(f_out, xi, w, tau)
    assert np.all(np.abs(H * T_out - 1) < 2.3 * np.abs(T_out - 1))
    # its l1 gain, the bound on peak amplification, is finite: measured 2.0-10.2 (4.71 for the paper's, 6 Hz)
    assert 1.5 < bl.gain() < 11.0


def test_streaming_block_is_the_filter_and_obeys_its_l1_bound():
    # after the fade-in the block is the LTI filter 1 + Q F: its output equals the batch filter (measured
    # 8e-16 m on 1e-2 m signals; 1e-12 allows the round-off of weights ~1e2), and no input can have its peak rate
    # or peak second difference amplified by more than ||h||_1 (these random walks: 1.05x and 0.99x of 4.71)
    rng = np.random.default_rng(7)
    bl = BandLimited(Inverse(XI, W, TAU, DT).response, DT, BAND, fade=DT)
    for _ in range(3):
        x = np.cumsum(rng.normal(0, 1e-4, 1500)) + rng.normal(0, 2e-4, 1500)
        x[:50] = 0.0  # from rest, past the one-step fade
        bl.reset(np.zeros(1))
        u = np.array([bl.step(x[k : k + 1])[0] for k in range(x.size)])
        ref = x + np.convolve(signal.sosfilt(bl.lowpass.sos, x), bl.weights)[: x.size]
        assert np.max(np.abs(u[2:] - ref[2:])) < 1e-12
        for order in (1, 2):
            assert np.max(np.abs(np.diff(u, order))) <= bl.gain() * np.max(np.abs(np.diff(x, order)))


def test_reset_on_a_ramp_starts_without_a_transient():
    # reset(x0, rate) puts the block on the straight past it would have filtered for ever: fed the same ramp
    # afterwards, its output is the steady ramp response at once (x + rate (L - 0)), the lead L = H'(0)
    bl = BandLimited(Inverse(XI, W, TAU, DT).response, DT, BAND, fade=DT)
    rate = 0.03
    bl.reset(np.array([0.01]), np.array([rate]))
    u = np.array([bl.step(np.array([0.01 + (k + 1) * DT * rate]))[0] for k in range(200)])
    v = np.diff(u) / DT
    assert np.max(np.abs(v - rate)) < 1e-9  # measured 2e-12 m/s: the ramp passes with its rate


def test_blocks_start_at_rest_and_clone():
    # a loaded start (30 mm, -12 mm) passes unchanged (DC gain 1: the taps sum to C(0) - 1 = 0; round-off of
    # weights ~1e2 to 1e4 (the adaptive's derivatives): 1e-12 relative), and a cloned state continues bit for
    # bit as the original
    x0 = np.array([30e-3, -12e-3])
    t = np.arange(300) * DT
    x = x0[None, :] + 1e-3 * np.sin(2 * np.pi * 3 * t)[:, None]
    for comp in (make_compensator("inverse", dt=DT, band=BAND, n=2), make_compensator("polynomial", dt=DT,
                 delay=14.3e-3, order=1, band=BAND, n=2), Adaptive(DT, band=BAND, n=2)):
        for _ in range(3):
            assert np.allclose(comp.step(x0, x0), x0, rtol=1e-12, atol=0)
        for k in range(150):
            comp.step(x[k], x[k])
        saved = comp.state.clone()
        a = [comp.step(x[k], x[k]).copy() for k in range(150, 300)]
        comp.state = saved
        b = [comp.step(x[k], x[k]).copy() for k in range(150, 300)]
        assert np.array_equal(np.array(a), np.array(b))


def test_errors():
    with pytest.raises(VbcsError) as e:
        make_compensator("inverse", dt=DT, band=200.0)
    assert str(e.value) == ("compensation band 200 Hz must be below 166.667 Hz (its low-pass at 3 x the band "
                            "must be below the Nyquist frequency)")
    with pytest.raises(VbcsError) as e:
        BandLimited(Inverse().response, DT, -1.0)
    assert str(e.value) == "compensation band must be a positive number, got -1.0"
    with pytest.raises(VbcsError) as e:
        bandlimit.fit_taps(lambda f: 1j + 0 * f, 6.0, DT, bandlimit.band_lowpass(6.0, DT).sos)
    assert str(e.value) == "the ideal compensator must be real at DC, got 1j"
    with pytest.raises(VbcsError) as e:
        peaks(np.zeros(2), DT)
    assert str(e.value) == "peaks needs a 1-D series of at least 3 samples, got shape (2,)"


# ----------------------------------------- envelope over tracks and speeds

def crossing_target(overrides):
    """Contact displacement (bridge + roughness) of a Case 1 crossing, from the numerical engine:
    x[k] at t_k, so x[k + 1] is what step k must achieve."""
    scenario = load(CASE1, overrides)
    return run_engine(make_engine("handcoded", scenario.to_setup()))["contact1.disp"]


def drive(name, x, band=BAND):
    """(commands, compensator) of a compensator driven by target x through the paper's actuator (closed
    loop for the adaptive one), set up as ``vbcs hybrid`` sets it up: on the target's straight past."""
    act = ActuatorModel(XI, W, TAU, DT, 1)
    p = dict(n=1, dt=DT, delay=act.lag, xi=XI, w=W, tau=TAU, band=band)
    if name == "polynomial":
        p["order"] = 1
    if name == "adaptive":
        p["a_init"] = (1.0, act.lag, 1.0 / W**2)
    comp = make_compensator(name, **p)
    act.reset(x[:1])
    comp.reset(x[:1], np.array([(x[1] - x[0]) / DT]))
    u, m = np.empty(x.size), x[:1].copy()
    u[0] = x[0]
    for k in range(x.size - 1):
        u[k + 1] = comp.step(x[k + 1 : k + 2], m)[0]
        m = act.step(u[k + 1 : k + 2])
    return u, comp


def tabulated(tmp, kind, seed, roughness="A"):
    """A profile CSV: "measured" = a track of a roughness class sampled every 0.05 m (linear in between, so
    its slope jumps at every node), "step" = a 2 mm step at x = 12 m (a joint, over 1 mm)."""
    x = np.arange(-10.0, 60.0, 0.05)
    r = make_profile(roughness, seed)(x)
    if kind == "step":
        x, r = np.array([-10.0, 12.0, 12.001, 60.0]), np.array([0.0, 0.0, 2e-3, 2e-3])
    path = tmp / f"{kind}{seed}{roughness}.csv"
    path.write_text("x,r\n" + "".join(f"{a:.4f},{b:.6e}\n" for a, b in zip(x, r)))
    return path


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(track=st.sampled_from(["A", "B", "C", "D", "measured", "step"]), seed=st.integers(0, 50),
       speed=st.floats(40.0, 300.0))
def test_commands_are_bounded_by_the_target_on_any_track(tmp_path, track, seed, speed):
    """Over classes A-D, seeds, 40-300 km/h and tabulated tracks, driven by the engine's targets:

    - polynomial and inverse compensation never ask more than G = ||h||_1 (4.4, 4.7) times the target's peak
      rate, acceleration and stroke: the bound of an LTI filter (the straight past they start on continues
      the target's first difference; the 20 ms fade-in adds at most 0.03 m/s at 30 mm/s). Measured ratios over
      6 tracks x 4 speeds x 2 seeds: rate 1.04-2.79, acceleration 0.80-3.17, stroke 1.06-1.72; the exact
      compensators asked up to 34x (rate) and 140x (acceleration) on the 0.05 m track;
    - adaptive compensation, which starts from the model's inverse, asks within 10 % of what the inverse asks
      (measured 0.98-1.005 of it): learning adds no command jumps of its own (before its coefficients were
      smoothed it asked 5300 m/s^2 at Case 2's first span entry, against the inverse's 32);
    - so the commands are inside the default envelope whenever the target is inside 1 / G of it."""
    roughness = [f"roughness.file=\"{tabulated(tmp_path, track, seed)}\""] if track in ("measured", "step") \
        else [f'roughness.class="{track}"', f"roughness.seed={seed}"]
    x = crossing_target(roughness + [f"run.speed_kmh={speed}"])
    px = peaks(x, DT)
    asked = {}
    for name in ("polynomial", "inverse", "adaptive"):
        u, comp = drive(name, x)
        asked[name] = pu = peaks(u, DT)
        if name != "adaptive":
            G = comp.gain()
            for q in ("rate", "acceleration", "stroke"):
                assert pu[q] <= G * px[q], (name, q, pu, px, G)
            if px["rate"] <= V_LIM / G and px["acceleration"] <= A_LIM / G:
                assert pu["rate"] <= V_LIM and pu["acceleration"] <= A_LIM
    for q in ("rate", "acceleration", "stroke"):
        assert asked["adaptive"][q] <= 1.1 * asked["inverse"][q], (q, asked)


def test_track_demand_is_the_target_less_the_bridge():
    # the roughness alone, sampled along the path, against the engine's contact displacement: the bridge
    # adds its deflection's rate (~0.01 m/s) and little acceleration; within 5 % on class A, 100 km/h
    x = crossing_target(['roughness.class="A"', "roughness.seed=5"])
    d = track_demand(make_profile("A", 5), 0.0, 25.0, 100 / 3.6, DT)
    p = peaks(x, DT)
    assert d["rate"] == pytest.approx(p["rate"], rel=0.05)
    assert d["acceleration"] == pytest.approx(p["acceleration"], rel=0.05)


def test_adaptive_band_limited_follows_another_actuator():
    # band-limited, the adaptive compensator still learns an actuator it was not told about (tau = 2.3 ms: lag
    # 16.09 ms) on the smooth three-sine target of test_actuator_control: a1 measured 16.07 ms (bound 0.2 ms),
    # and it tracks better (J2 3.0 %) than the band-limited inverse built on the nominal tau = 0.5 ms (4.5 %),
    # close to that inverse on its own actuator (2.3 %: the 3-tap fit's in-band error, 0.015-0.025 at 1-3 Hz)
    from test_actuator_control import X, closed_loop, settled_tracking

    other = ActuatorModel(XI, W, 2.3e-3, DT)
    comp = Adaptive(DT, band=BAND)
    j2 = settled_tracking(closed_loop(comp, other, x=X))["J2"]
    assert comp.state.a[0, 1] == pytest.approx(2 * XI / W + 2.3e-3 - DT / 2, abs=0.2e-3)
    nominal = BandLimited(Inverse(XI, W, TAU, DT).response, DT, BAND)
    assert j2 < settled_tracking(closed_loop(nominal, other, x=X))["J2"]
    assert j2 < 4.0


def test_polynomial_band_limited_fits_its_own_extrapolator():
    # band-limited polynomial extrapolation is the Lagrange extrapolator inside the band: measured
    # |H / P - 1| <= 0.043 up to 6 Hz (at the band edge) for order 1 at the loop's 14.29 ms
    lag = ActuatorModel(XI, W, TAU, DT).lag
    p = Polynomial(1, lag, DT)
    bl = BandLimited(p.response, DT, BAND)
    f = np.linspace(0.0, BAND, 121)
    assert np.max(np.abs(bl.response(f) / p.response(f) - 1)) < 0.05


# ------------------------------------------------------- in the hybrid loop

def vertical_command_peaks(out, n):
    d = read_timeseries(out / "timeseries.csv")
    return [peaks(d[f"act{a}.cmd"], DT) for a in range(1, n + 1)]


def test_case1_on_a_tabulated_track_asks_what_an_actuator_can_do(tmp_path):
    """Case 1 over a tabulated roughness (its own, sampled every 0.05 m; 100 km/h),
    whose target moves at 0.27 m/s at most; the exact inverse asked 9.3 m/s (17700 m/s^2) and adaptive 3.7 m/s.
    Band-limited, every compensator stays inside the default envelope (measured 0.56-0.58 m/s, 163-167 m/s^2)
    with the midspan within 1 % (measured 0.45-0.66 %); the exact inverse now meets the 1 m/s interlock."""
    track = [f"roughness.file=\"{tabulated(tmp_path, 'measured', 1, 'paper')}\""]
    for comp in ("polynomial", "inverse", "adaptive"):
        s = hybrid(CASE1, track, "handcoded", tmp_path / comp, compensation=comp)
        assert s["metrics"]["span1.mid.disp"]["rmsd"] < 0.01, comp
        (p,) = vertical_command_peaks(tmp_path / comp, 1)
        assert p["rate"] <= V_LIM and p["acceleration"] <= A_LIM, (comp, p)
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, track + ["hybrid.compensation_band_hz=0"], "handcoded", tmp_path / "exact",
               compensation="inverse", reference=False)
    assert re.search(r"exceeds the (velocity limit 1 m/s|acceleration limit 250 m/s\^2)", str(e.value)), str(e.value)


@pytest.mark.parametrize("band", ["200", "1e-8"])  # 1e-8 Hz: an SVD that did not converge (a traceback) once
def test_a_band_the_step_cannot_resolve_is_refused_before_the_test(tmp_path, band):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "hybrid", str(CASE1), "--set",
                        f"hybrid.compensation_band_hz={band}", "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip() == (
        f"vbcs: error: {CASE1}: hybrid.compensation_band_hz: expected 0 (the exact compensators) or from 0.106 Hz "
        f"(a roll-off delay of at most 1 s) to below 166.667 Hz at dt = 0.001 s, got {float(band):g}")
    assert not (tmp_path / "timeseries.csv").exists()


def test_case2_adaptive_commands_stay_in_the_envelope(tmp_path):
    # Case 2's span gaps kink every wheel's target (0.073 m/s, 62 m/s^2); the exact adaptive compensator asked
    # 3.5 m/s and 6900 m/s^2 there. Band-limited and smoothed: measured 0.14 m/s, 65 m/s^2 on the 8 vertical
    # actuators (the kink itself passes), and every Table 6 channel within 5 % (measured worst 2.1 %, midspan)
    s = hybrid(CASE2, [], "handcoded", tmp_path, compensation="adaptive")
    for ch in ("span1.mid.disp", "contact33.disp", "car3.body.disp", "car3.bogie1.disp"):
        assert s["metrics"][ch]["rmsd"] < 0.05, (ch, s["metrics"][ch])
    for p in vertical_command_peaks(tmp_path, 8):
        assert p["rate"] <= V_LIM and p["acceleration"] <= A_LIM, p
