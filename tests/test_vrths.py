"""The RTHS benchmark (Silva et al. 2020): its plant (hybrid/lab/vrths.py), its problem and Table 3
(studies/vrths*.py)."""

import doctest
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.signal import ss2tf

from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.lab import vrths as plant_module
from vbcs_mb.hybrid.lab import vrths_noise
from vbcs_mb.hybrid.lab.vrths import (FrameLoad, VrthsParams, VrthsPlant, quantise, samples_per_step, state_space,
                                      transfer_function, valve_mode)
from vbcs_mb.studies import vrths_frame
from vbcs_mb.studies.vrths import criteria, run_case
from vbcs_mb.studies.vrths_frame import Frame, SampleController, published

EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "40"))
M_E, K_E = 29.13, 1.19e6
C_E = 2 * 0.0097 * np.sqrt(K_E * M_E)
DT = 1.0 / 4096


def quiet(**kw):
    return VrthsParams(noise=0.0, **kw)


def test_doctests_pass():
    for module in (plant_module, vrths_noise, vrths_frame):
        assert doctest.testmod(module).failed == 0, module.__name__


def block_diagram(p, s, m=M_E, c=C_E, k=K_E):
    """x / u of the benchmark's Fig. 11 at complex s, loop by loop (F1_input_file.m's feedback())."""
    Gs = p.a1_beta0 / (s**2 + p.beta1 * s + p.beta2)
    Ga, Ge = 1 / (s + p.a3), 1 / (m * s**2 + c * s + k)
    G0 = Ga * Ge / (1 + Ga * Ge * p.a2 * s)  # the CSI loop
    return p.gain * Gs * G0 / (1 + Gs * G0)  # the unity displacement feedback


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(st.floats(300, 600), st.floats(5e4, 2e5), st.floats(-3, 10), st.floats(5e5, 3e6), st.floats(1e6, 1e7))
def test_state_space_is_eq21_and_the_block_diagram(beta1, beta2, a3, k, a2):
    p = quiet(beta1=beta1, beta2=beta2, a3=a3, a2=a2)
    num, den = transfer_function(p, M_E, C_E, k)
    A, B = state_space(p, [[M_E]], [[C_E]], [[k]], 1)
    Cx = np.zeros((1, A.shape[0]))
    Cx[0, 0] = 1.0
    n2, d2 = ss2tf(A, B, Cx, np.zeros((1, 1)))
    assert np.allclose(d2, den / den[0], rtol=1e-7, atol=0)  # the same characteristic polynomial (Eq. 22)
    for f in (0.1, 1.0, 10.0, 50.0, 200.0):
        s = 2j * np.pi * f
        h = np.polyval(num, s) / np.polyval(den, s)
        ss = (Cx @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B))[0, 0]
        assert abs(h - block_diagram(p, s, k=k)) < 1e-9 * abs(h) and abs(ss - h) < 1e-7 * abs(h)


def test_published_coefficients():
    # paper Table 2 and F1_input_file.m; the loaded plant's modes, DC gain and the lag of a 1 Hz command
    p = VrthsParams()
    assert (p.a1_beta0, p.beta1, p.beta2, p.a2, p.a3, p.gain) == (2.1283e13, 425.0, 9.9976e4, 4.2297e6, 3.3, 1.0261)
    num, den = transfer_function(p, M_E, C_E, K_E)
    assert num[0] / den[-1] == pytest.approx(1.0261 * 2.1283e13 / (K_E * 3.3 * 9.9976e4 + 2.1283e13), rel=1e-12)
    poles = np.roots(den)
    hz = sorted(abs(poles.imag) / (2 * np.pi))
    assert hz[-1] == pytest.approx(67.13, abs=0.01)  # the oil column on the specimen, 1.9 % damped
    assert min(-poles.real) == pytest.approx(8.0037, rel=1e-4) and np.all(poles.real < 0)


def test_the_valve_is_second_order():
    # Q / (gain u - x) of the sampled state space is a1_beta0 / (s^2 + beta1 s + beta2) at every frequency
    p = quiet()
    hz, zeta = valve_mode(p)
    assert hz == pytest.approx(np.sqrt(9.9976e4) / (2 * np.pi)) and zeta == pytest.approx(425 / (2 * np.sqrt(9.9976e4)))
    A, B = state_space(p, [[M_E]], [[C_E]], [[K_E]], 1)
    for f in (1.0, 50.3, 300.0):
        s = 2j * np.pi * f
        z = np.linalg.solve(s * np.eye(5) - A, B[:, 0])
        x, Q = z[0], z[3]
        assert Q / (p.gain - x) == pytest.approx(p.a1_beta0 / (s**2 + p.beta1 * s + p.beta2), rel=1e-9)


def test_samples_are_the_continuous_solution():
    # exact zero-order hold: the samples equal an adaptive Radau integration of the same held command
    p = quiet(adc_bits=60)  # converters fine enough to vanish (below 1e-17 m)
    plant = VrthsPlant(p, FrameLoad(M_E, C_E, K_E), 4 * DT)
    plant.reset()
    cmd = 1e-3 * np.sin(2 * np.pi * 7 * 4 * DT * np.arange(40))
    got = np.array([plant.step(np.array([c]))[0][0] for c in cmd])
    A, B = plant.A_continuous, plant.B_continuous[:, 0]
    z, want = np.zeros(5), []
    for c in cmd:
        z = solve_ivp(lambda t, y: A @ y + B * c, (0, 4 * DT), z, method="Radau", rtol=1e-11, atol=1e-16).y[:, -1]
        want.append(z[0])
    assert np.max(np.abs(got - want)) < 1e-7 * np.max(np.abs(want))


def test_multirate_ratio_is_whole_and_exact():
    assert samples_per_step(4 / 4096, 4096) == 4 and samples_per_step(1e-3, 4000) == 4
    with pytest.raises(VbcsError, match=r"run.dt = 0.001 s is 4.096 samples, expected a whole number \(e.g. run.dt = "
                                        r"0.0009765625 s for 4\)"):
        samples_per_step(1e-3, 4096)
    # 4 samples per step under one held command = 4 steps of one sample under the same command
    a, b = VrthsPlant(quiet(), FrameLoad(M_E, C_E, K_E), 4 * DT), VrthsPlant(quiet(), FrameLoad(M_E, C_E, K_E), DT)
    a.reset(), b.reset()
    for c in 1e-3 * np.cos(np.arange(30)):
        xa = a.step(np.array([c]))[0]
        for _ in range(4):
            xb = b.step(np.array([c]))[0]
        assert xa == pytest.approx(xb, abs=1e-15)


def test_quantisation_step_and_range():
    p = quiet()
    assert p.adc_step == pytest.approx(7.6 / 2**18 * 7.89e-3) and p.adc_limit == pytest.approx(3.8 * 7.89e-3)
    plant = VrthsPlant(p, FrameLoad(M_E, C_E, K_E), DT)
    plant.reset()
    assert plant.step(np.array([0.49 * p.adc_step]))[0][0] == 0.0  # below half a step: the D/A sends 0
    x = [plant.step(np.array([2e-3]))[0][0] for _ in range(200)]
    q = np.array(x) / p.adc_step
    assert np.allclose(q, np.round(q), atol=1e-6) and len(set(x)) > 20  # on the grid, and moving
    assert plant.step(np.array([0.05]))[0][0] <= p.adc_limit + 1e-15  # the A/D's range


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(st.lists(st.floats(-10, 10), min_size=1, max_size=20), st.floats(1e-6, 1.0), st.floats(0.1, 5.0))
def test_quantise_is_the_nearest_step_within_the_range(x, step, limit):
    x = np.array(x)
    q = quantise(x, step, limit)
    inside = np.abs(x) <= limit
    assert np.all(np.abs(q[inside] - x[inside]) <= step / 2 * (1 + 1e-9))
    assert np.all(np.abs(q) <= limit + step / 2 * (1 + 1e-9))
    assert np.allclose(quantise(q, step, limit), q, rtol=0, atol=1e-12 * step)  # idempotent


def test_force_saturates_at_the_capacity():
    plant = VrthsPlant(quiet(), FrameLoad(M_E, C_E, K_E), DT)
    plant.reset()
    forces = [plant.step(np.array([0.02]))[1][0] for _ in range(400)]  # 20 mm on a 1.19e6 N/m floor: 24 kN asked
    assert max(forces) == pytest.approx(8900.0, rel=1e-12) and plant.saturated > 0
    assert plant.force_max == pytest.approx(8900.0, rel=1e-12)
    weak = VrthsPlant(quiet(capacity=3000.0), FrameLoad(M_E, C_E, K_E), DT)
    weak.reset()
    assert max(weak.step(np.array([0.02]))[1][0] for _ in range(400)) == pytest.approx(3000.0, rel=1e-12)


def test_noise_is_the_published_rms_and_seeded():
    def noise(seed):
        plant = VrthsPlant(VrthsParams(seed=seed), FrameLoad(M_E, C_E, K_E), DT)
        plant.reset()
        return np.array([np.concatenate(plant.step(np.zeros(1))) for _ in range(20000)])

    a = noise(3)
    assert np.std(a[:, 0]) == pytest.approx(0.002 * 7.89e-3, rel=0.03)  # 0.002 V of 7.89 mm/V: 15.8 um
    assert np.std(a[:, 1]) == pytest.approx(0.002 * 1096, rel=0.03)  # 2.19 N
    assert np.array_equal(a, noise(3)) and not np.array_equal(a, noise(4))


def test_the_benchmarks_generator_is_the_minimal_standard_and_polar():
    # Park & Miller (1988)'s check of the minimal standard: from u = 1, the 10,000th draw is 1043618065
    assert int(vrths_noise._powers(10000)[-1]) == 1043618065
    assert vrths_noise.state_of_seed(0) == 1144108930 and vrths_noise.state_of_seed(1) == 65536
    g = vrths_noise.MinimalStandardNormal(0)
    a = np.concatenate([g.standard_normal(k) for k in (1, 0, 4095, 9000, 3)])  # any split: one stream
    u, want = vrths_noise.state_of_seed(0), []  # the polar method, one try at a time
    while len(want) < a.size:
        u1 = u = 16807 * u % (2**31 - 1)
        u2 = u = 16807 * u % (2**31 - 1)
        v1, v2 = 2 * u1 / (2**31 - 1) - 1, 2 * u2 / (2**31 - 1) - 1
        if (s := v1 * v1 + v2 * v2) <= 1:
            want.append(v1 * np.sqrt(-2 * np.log(s) / s))
    assert np.allclose(a, want, rtol=1e-13, atol=0) and g.state == u
    z = vrths_noise.MinimalStandardNormal(7).standard_normal(200000)
    assert abs(z.mean()) < 4 / np.sqrt(z.size) and z.std() == pytest.approx(1.0, abs=0.01)


def test_the_benchmarks_noise_is_one_sequence_on_both_sensors():
    def noise(**kw):
        plant = VrthsPlant(VrthsParams(noise_source="benchmark", **kw), FrameLoad(M_E, C_E, K_E), DT)
        plant.reset()
        return np.array([np.concatenate(plant.step(np.zeros(1))) for _ in range(5000)])

    a, p = noise(), VrthsParams()
    z = vrths_noise.MinimalStandardNormal(0).standard_normal(5001)[1:]  # sample 0 is the reset's
    assert np.allclose(a[:, 1] / p.noise_force, z, rtol=1e-12)  # the load cell: the block's normals, scaled
    x = z * p.noise_disp  # the LVDT: the same normals (no motion: the plant stays at 0), through the A/D
    assert np.allclose(a[:, 0], quantise(x, p.adc_step, p.adc_limit), rtol=0, atol=1e-18)
    assert not np.array_equal(noise(seed=1), a)
    with pytest.raises(VbcsError, match="hybrid.vrths_noise_source must be one of 'independent', 'benchmark', "
                                        "got 'simulink'"):
        VrthsParams(noise_source="simulink")


def test_frame_data_are_the_papers_frame():
    # C from modal damping (paper Eqs. 2-3) and the frequencies of M, K
    for case, (mass, zeta) in {1: (1000, 0.05), 2: (1100, 0.04), 3: (1300, 0.03), 4: (1000, 0.03)}.items():
        f = Frame.of(case)
        assert np.allclose(f.M, mass * np.eye(3))
        w2, phi = np.linalg.eig(np.linalg.solve(f.M, f.K))
        w = np.sqrt(w2.real)
        modal = np.diag(phi.T @ f.M @ phi)
        C = np.linalg.inv(phi.T) @ np.diag(2 * zeta * w * modal) @ np.linalg.inv(phi)
        assert np.allclose(C, f.C, rtol=1e-3, atol=1e-3 * np.abs(f.C).max())  # the package rounds w to 0.01 rad/s
    assert Frame.of(1).c_e == pytest.approx(2 * 0.0097 * np.sqrt(1.19e6 * 29.13))  # F1_input_file.m: 114.2 N s/m
    with pytest.raises(VbcsError, match="building case must be one of 1, 2, 3, 4, got 5"):
        Frame.of(5)


def test_the_reference_at_once_is_the_step_by_step_solution():
    from vbcs_mb.studies.vrths_frame import Substructure

    f = Frame.of(4)
    ag = np.random.default_rng(5).standard_normal(3000) * np.hanning(3000)
    once = Substructure(f.M, f.C, f.K, f.M, DT)
    x = once.run(ag)
    loop, want = Substructure(f.M, f.C, f.K, f.M, DT), []
    for k in range(len(ag)):
        want.append(loop.x.copy())
        loop.step(ag[k], ag[min(k + 1, len(ag) - 1)])
    assert np.allclose(x, want, rtol=0, atol=1e-11 * np.abs(want).max()) and np.abs(want).max() > 0
    assert np.allclose(once.z, loop.z, rtol=0, atol=1e-11 * np.abs(loop.z).max())


def test_sample_controller_is_tustins_pi_and_lead():
    c = SampleController(DT)
    s = lambda f: 2j * np.pi * f  # noqa: E731
    for f in (0.5, 5.0, 50.0):
        zq = np.exp(s(f) * DT)
        w = 2 / DT * (zq - 1) / (zq + 1)  # Tustin's s
        lead = (c.lead.b0 * zq + c.lead.b1) / (zq + c.lead.a1)
        assert lead == pytest.approx((50.83163360273612 * w + 8570.397339444286) / (w + 8570.397339444286), rel=1e-12)
        assert lead == pytest.approx(50.8 * (w + 168.6) / (w + 8570), rel=1e-3)  # the paper's rounding
        pi = (c.pi.b0 * zq + c.pi.b1) / (zq + c.pi.a1)
        assert pi == pytest.approx(2 + 95 / w, rel=1e-12)


def test_j1_follows_the_benchmarks_window():
    t = np.arange(20000) * DT
    x = np.sin(2 * np.pi * 1.3 * t) + 0.3 * np.sin(2 * np.pi * 4.1 * t)
    late = np.roll(x, 19)
    late[:19] = x[0]
    ref = np.column_stack([x, x, x])
    j = criteria(late, x, ref, ref, DT)
    assert j["J1"] == 19 * DT * 1e3  # integer lag: 4.64 ms, the published 4.6
    with pytest.raises(VbcsError, match="edge of the 0..49-sample lag window"):
        criteria(np.roll(x, 60), x, ref, ref, DT)


# J3 and J5 are peaks of the measured displacement's error, which carries 15.8 um of sensor noise: over 30 other
# seeds of the benchmark's generator case 1's J5 is 18.42 +- 0.15 (18.21-18.74). The published 19.0 is its seed 0:
# a 3.1-sigma draw at the error's peak (7.573 s). Our plant draws the benchmark's own sequence, so every J is held to
# the 0.5 (docs/actuator-csi.md, "The benchmark").


def off_table3(ours: dict, pub: dict) -> dict:
    """The J's 0.5 or farther from the published: {(case, J): difference}."""
    return {(c, j): ours[c][j] - pub[c][j] for c in ours for j in pub[c] if abs(ours[c][j] - pub[c][j]) >= 0.5}


@pytest.mark.heavy
def test_one_case_reproduces_table3():
    # case 1, the whole record (168,674 samples at 4096 Hz, every command through the gate), the benchmark's noise
    r = run_case(1)
    assert off_table3({"1": r["J"]}, published()) == {}, r["J"]
    assert r["saturated"] == 0 and r["force_max"] < 8900 and r["steps"] == 168674


@pytest.mark.skipif(not os.environ.get("VBCS_VRTHS_FULL"), reason="the four cases take ~4 min of CPU: VBCS_VRTHS_FULL=1")
def test_table3_all_cases(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "vrths", "--out", str(tmp_path / "v")],
                         capture_output=True, text=True, env=env, timeout=3000)
    assert run.returncode == 0, run.stderr
    ours = json.loads((tmp_path / "v/vrths.json").read_text())
    assert set(ours) == {"1", "2", "3", "4"} and all(set(ours[c]) == {f"J{j}" for j in range(1, 10)} for c in ours)
    assert off_table3(ours, published()) == {}


def test_cli_short_run_writes_the_files_and_refuses_bad_cases(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "vrths", "--cases", "5", "--out", str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--cases: expected building cases" in run.stderr
    from vbcs_mb import api

    r = api.vrths(tmp_path / "short", cases=(4,), t_end=8.0)
    assert set(r["table3"]) == {"4"} and (tmp_path / "short/summary.json").is_file()
    assert json.loads((tmp_path / "short/vrths.json").read_text())["4"]["J1"] == pytest.approx(r["table3"]["4"]["J1"])
    rows = (tmp_path / "short/case4/commands.csv").read_text().splitlines()
    assert rows[0] == "t,k,phase,act1.cmd"  # every command through the gate: the test's, then the safe ramp's
    phases = [row.split(",")[2] for row in rows[1:]]
    assert phases.count("test") == 8 * 4096 + 1 and set(phases[8 * 4096 + 1:]) == {"ramp"}
    assert float(rows[-1].split(",")[3]) == 0.0  # back at the start


def test_an_overloaded_benchmark_stops_at_the_interlock():
    # 7 mm on the 1.19e6 N/m floor is 8.3 kN: with the benchmark's specimen the stroke interlock trips first
    with pytest.raises(VbcsError, match=r"vrths case 3: interlock at t = .* exceeds the stroke limit 0.007 m .*the "
                                        r"actuator ramped back to its start through the gate: completed"):
        run_case(3, intensity=1.5, t_end=8.0)


# ---------------------------------------------------------------- the plant under a carriage: hybrid.actuator = "vrths"

CASE1 = ROOT / "scenarios/case1.toml"
LIGHT = ['hybrid.actuator="vrths"', "vehicle.mass=500.0", "vehicle.k=1.4e5", "vehicle.c=1000.0",
         "run.dt=0.0009765625", "run.t_end=0.3"]


def test_a_light_carriage_runs_through_vbcs_hybrid(tmp_path):
    from conftest import hybrid

    s = hybrid(CASE1, LIGHT + ['hybrid.compensation="none"'], "handcoded", tmp_path / "h")
    a = s["hybrid"]["actuator"]
    assert a["model"] == "vrths" and a["samples_per_step"] == 4 and a["saturated_samples"] == 0
    assert a["fastest_mode"]["growth_per_s"] < 0
    # (c: the undamped sprung mass would grow at 0.08 1/s through CSI, as with servo_hydraulic)
    # a 500 kg body on 1.4e5 N/m: the actuator holds its weight, 4905 N, and the dynamic force on top, within capacity
    assert 500 * 9.81 < a["force_max"] < 8900
    j = s["tracking"]["act1"]
    assert 0 < j["J1_ms"] < 40 and j["J2"] < 60  # the benchmark's plant without its PI + lead: ~25 ms of lag


def test_the_benchmarks_actuator_refuses_what_it_cannot_carry(tmp_path):
    from conftest import hybrid

    with pytest.raises(VbcsError, match=r"act1 holds 5.641e\+04 N at rest, beyond its capacity "
                                        r"hybrid.vrths_capacity = 8900 N"):
        hybrid(CASE1, ['hybrid.actuator="vrths"', "run.dt=0.0009765625", "run.t_end=0.1"], "handcoded", tmp_path / "a")
    with pytest.raises(VbcsError, match=r"run.dt = 0.001 s is 4.096 samples"):
        hybrid(CASE1, LIGHT[:4] + ["run.t_end=0.1"], "handcoded", tmp_path / "b")
    with pytest.raises(VbcsError, match="drives vertical actuators only"):
        hybrid(ROOT / "scenarios/case2.toml", ['hybrid.actuator="vrths"', "run.dt=0.0009765625", "run.t_end=0.1"],
               "handcoded", tmp_path / "c")


@pytest.mark.heavy
def test_perturbed_plants_are_the_benchmarks_normal_draws(tmp_path):
    from vbcs_mb.studies.draws import draws
    from vbcs_mb.studies.vrths import PERTURB, perturbed

    d = draws(PERTURB, 2000, seed=3)
    for key, sigma in (("beta1", 3.3), ("beta2", 3.3e3), ("a3", 1.3), ("k_e", 50e3)):
        v = np.array([x[key] for x in d])
        assert abs(v.mean() - PERTURB[key]["mean"]) < 4 * sigma / np.sqrt(2000) and v.std() == pytest.approx(sigma,
                                                                                                             rel=0.07)
    r = perturbed(2, seed=3, out=tmp_path, cases=(4,), t_end=7.0)
    saved = json.loads((tmp_path / "vrths-perturbed.json").read_text())
    assert r["4"]["J2"]["n"] == 2 and saved["draws"] == draws(PERTURB, 2, 3)
    j2 = [row["J2"] for row in saved["runs"]["4"]]
    assert j2[0] != j2[1] and r["4"]["J2"]["min"] == min(j2)


def test_vbcs_lab_serves_the_benchmarks_plant():
    from vbcs_mb.hybrid.experiment import lab_site
    from vbcs_mb.scenario.loader import load

    site = lab_site(load(CASE1, LIGHT))  # what `vbcs lab` serves: the same LocalSite
    assert isinstance(site.plant, VrthsPlant) and site.plant.r == 4
    site.connect()
    assert site.get_daq().force[0] == pytest.approx(500 * 9.81, abs=10)  # the load cell at rest: weight + noise
    bench = lab_site(load(CASE1, LIGHT + ['hybrid.vrths_noise_source="benchmark"', "hybrid.vrths_seed=4"])).plant.p
    assert bench.noise_source == "benchmark" and bench.seed == 4 and site.plant.p.noise_source == "independent"
