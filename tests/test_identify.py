"""Identification of the loaded plant (hybrid/ident/): the experiment through the gate, the fit, the file."""

import doctest
import json

import numpy as np
import pytest
from conftest import ROOT

from vbcs_mb import api
from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.experiment import experimental_setup, limits, virtual_lab
from vbcs_mb.hybrid.config import HybridConfig
from vbcs_mb.hybrid.ident import excite, fit, plant as plant_module
from vbcs_mb.hybrid.ident.model import servo_model
from vbcs_mb.hybrid.ident.plant import load_plant
from vbcs_mb.hybrid.ident.session import IdentifyOptions, fit_record, identify
from vbcs_mb.hybrid.lab.actuator import continuous_poles, discretise
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"
QUICK = ['hybrid.identify_period=0.5']  # lines every 2 Hz: a shortened experiment for the tests


def lab(sets=()):
    sc = load(CASE1, list(sets))
    setup, cfg = sc.to_setup(), HybridConfig.from_scenario(sc)
    xs = experimental_setup(setup, cfg, sc.path)
    return sc, setup, cfg, virtual_lab(setup, cfg, xs)


def test_doctests_pass():
    for mod in (excite, fit, plant_module):
        assert doctest.testmod(mod).failed == 0


def eq15_discrete(f, dt=1e-3, xi=1.5, w=210.0, tau=5e-4):
    """The DAQ of step k per command of step k, exactly: x_{k+1} = Phi x_k + G1 u_{k-d-1} + G2 u_{k-d}."""
    Phi, G1, G2, d = discretise(xi, w, tau, dt)
    z = np.exp(2j * np.pi * np.asarray(f) * dt)
    return np.array([z_ * np.linalg.solve(z_ * np.eye(2) - Phi, G1 * z_ ** (-d - 1) + G2 * z_ ** (-d))[0] for z_ in z])


def test_eq15_identified_is_its_known_transfer_function():
    sc, setup, cfg, site = lab(QUICK)
    p = identify(site, limits(cfg), setup.dt, IdentifyOptions.from_hybrid(cfg))
    f = np.linspace(0.5, 100.0, 200)
    G = p.displacement(f)[:, 0, 0]
    # noiseless data, 0.1 % floor of the order's criterion: the model within 0.2 % of the exact discrete
    # Eq. 15 over the identified band (1.2e-5 measured)
    assert np.max(np.abs(G / eq15_discrete(f) - 1)) < 2e-3
    # its poles: Eq. 15's -80.2 and -549.8 rad/s (the delay's half step adds none: a zero)
    real = sorted(m["pole_rad_s"][0] for m in p.modes if m["hz"] == 0.0)
    for pole in continuous_poles(1.5, 210.0):
        assert min(abs(r - pole) for r in real) < 0.005 * abs(pole)
    # the undamped sprung mass (c = 0) on its spring: 2.65 Hz (sqrt(k / m) / 2 pi), no damping
    mode = min((m for m in p.modes if m["hz"] > 0), key=lambda m: abs(m["hz"] - 2.65))
    assert mode["hz"] == pytest.approx(np.sqrt(1.595e6 / 5750.0) / (2 * np.pi), rel=1e-3)
    assert abs(mode["damping"]) < 1e-3


def stiff_lab():
    """One servo-hydraulic actuator under a 1200 kg mass on a 5e6 N/m spring, 4 % damped: the loaded mode at
    10.06 Hz with 1.16 % damping (the actuator's interaction takes most of the spring's; at 2 % it is unstable)."""
    c = 2 * 0.04 * np.sqrt(5e6 * 1200.0)
    return lab(QUICK + ['hybrid.actuator="servo_hydraulic"', "vehicle.k=5e6", "vehicle.mass=1200.0",
                        f"vehicle.c={c}"])


def test_servo_hydraulic_loaded_mode_recovered_and_noisy_data_too():
    sc, setup, cfg, site = stiff_lab()
    exact = servo_model(site.plant)
    truth = min((m for m in exact.modes if 5 < m["hz"] < 100), key=lambda m: m["damping"])
    p = identify(site, limits(cfg), setup.dt, IdentifyOptions.from_hybrid(cfg))
    got = min((m for m in p.modes if 5 < m["hz"] < 100), key=lambda m: abs(m["hz"] - truth["hz"]))
    # noiseless: the mode to 0.1 % in frequency and 2 % in damping
    assert got["hz"] == pytest.approx(truth["hz"], rel=1e-3)
    assert got["damping"] == pytest.approx(truth["damping"], rel=0.02)
    f = np.linspace(1.0, 100.0, 300)
    err = np.abs(p.response(f) - exact.response(f)) / np.abs(exact.response(f)).max(axis=0)
    assert err.max() < 0.01  # every channel within 1 % of its peak, in the identified band


def test_noisy_measurements_still_give_the_mode():
    """Sensor noise of 1 % of the displacement's rms and of the force's: the noise floor sets the order."""
    sc, setup, cfg, site = stiff_lab()
    exact = servo_model(site.plant)
    truth = min((m for m in exact.modes if 5 < m["hz"] < 100), key=lambda m: m["damping"])
    opts = IdentifyOptions.from_hybrid(cfg)
    from vbcs_mb.hybrid.gate import CommandGate

    ex = excite.Excitation.design(setup.dt, 1, opts.period, opts.band_hz, amplitude=opts.amplitude,
                                  velocity=cfg.velocity_limit, acceleration=cfg.acceleration_limit)
    site.connect()
    rec = excite.run_excitation(site, CommandGate(site.actuators, limits(cfg), setup.dt), ex, np.array([True]))
    assert rec.completed
    rng = np.random.default_rng(5)
    y_rms = np.array([rec.disp.std(), rec.force.std()])
    p = fit_record(ex, rec, np.array([True]), ["act1"], setup.dt,
                   noise_std=lambda shape: rng.normal(size=shape) * 0.01 * y_rms[None, :])
    got = min((m for m in p.modes if 5 < m["hz"] < 100), key=lambda m: abs(m["hz"] - truth["hz"]))
    # 1 % noise: the frequency to 1 %, the damping to 25 % (its half-power width is ~1.5 lines of 2 Hz)
    assert got["hz"] == pytest.approx(truth["hz"], rel=0.01)
    assert got["damping"] == pytest.approx(truth["damping"], rel=0.25)


def test_the_excitation_passes_the_gate_and_is_logged(tmp_path):
    p = api.identify(load(CASE1, QUICK), out=tmp_path)
    rows = (tmp_path / "commands.csv").read_text().splitlines()
    assert rows[0] == "t,k,phase,act1.cmd"
    phases = [r.split(",")[2] for r in rows[1:]]
    n = p.excitation["steps"]
    assert phases[:n] == ["identify"] * n and set(phases[n:]) <= {"ramp"}
    cmd = np.array([float(r.split(",")[3]) for r in rows[1:]])
    # inside a quarter of the velocity (1 m/s) and acceleration (250 m/s^2) limits, within 1 mm of the start
    assert np.abs(np.diff(cmd)).max() / 1e-3 <= 0.25 + 1e-9
    assert np.abs(np.diff(cmd, 2)).max() / 1e-6 <= 0.25 * 250 + 1e-6
    assert np.abs(cmd - cmd[0]).max() <= 1e-3 + 1e-12
    assert p.excitation["commands_sent"] == len(rows) - 1 and p.excitation["safe_ramp"]["completed"]
    again = load_plant(tmp_path / "plant.json", 1e-3, ("act1",))
    np.testing.assert_array_equal(again.A, p.A)
    assert json.loads((tmp_path / "plant.json").read_text())["format"] == "vbcs-plant"


def test_a_trip_stops_the_identification_with_its_reason():
    sc = load(CASE1, QUICK + ["hybrid.tracking_limit=1e-5"])  # the actuator lags its command by more
    with pytest.raises(VbcsError, match=r"^identification stopped: interlock at t = [0-9.]+ s: act1 measured "
                                        r"displacement .* beyond the tracking limit 1e-05 m; safe ramp completed$"):
        api.identify(sc)


def test_a_plant_file_of_another_loop_is_refused(tmp_path):
    api.identify(load(CASE1, QUICK), out=tmp_path)
    with pytest.raises(VbcsError, match=r"identified at dt = 0.001 s, this test runs at 0.0005 s: identify again$"):
        load_plant(tmp_path / "plant.json", 5e-4)
    with pytest.raises(VbcsError, match=r"identified for actuators act1, this test drives act1, act2: identify again"):
        load_plant(tmp_path / "plant.json", 1e-3, ("act1", "act2"))
    with pytest.raises(VbcsError, match=r"no such plant file \(make one with vbcs identify SCENARIO --out "):
        load_plant(tmp_path / "missing.json")


def test_over_the_link_the_lab_gives_the_same_plant(tmp_path):
    """The excitation crosses the authenticated link like test commands: the same plant as in process."""
    from vbcs_mb.hybrid.experiment import lab_site
    from vbcs_mb.hybrid.link.auth import make_key_file
    from vbcs_mb.hybrid.link.labserver import LabServer

    sc = load(CASE1, QUICK)
    local = api.identify(sc)
    key = tmp_path / "lab.key"
    k = make_key_file(key)
    with LabServer(lambda: lab_site(sc), key=k) as server:
        remote = api.identify(sc, site=server.url, key_file=key, out=tmp_path / "remote")
    f = np.linspace(1.0, 100.0, 100)
    np.testing.assert_allclose(remote.response(f), local.response(f), rtol=1e-6, atol=1e-12)
    assert remote.site == server.url
