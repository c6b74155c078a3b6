"""The design on the identified plant and the loop check before the first command (hybrid/design.py,
hybrid/loopcheck.py, hybrid/prepare.py, hybrid/substructure.py)."""

import doctest
import os

import numpy as np
import pytest
from conftest import ROOT

from vbcs_mb.hybrid import design as design_module
from vbcs_mb.hybrid.bandlimit import BandLimited
from vbcs_mb.hybrid.config import HybridConfig
from vbcs_mb.hybrid.control import LoopController
from vbcs_mb.hybrid.experiment import experimental_setup, limits, virtual_lab
from vbcs_mb.hybrid.ident.model import servo_model
from vbcs_mb.hybrid.loopcheck import LoopRefused, closed_loop, compensator_tf, growth
from vbcs_mb.hybrid.prepare import prepare
from vbcs_mb.hybrid.substructure import FrozenSubstructure, crossing_times
from vbcs_mb.scenario.loader import load

CASE1, CASE2 = ROOT / "scenarios/case1.toml", ROOT / "scenarios/case2.toml"


def test_doctests_pass():
    assert doctest.testmod(design_module).failed == 0


def lab_model(folder, *sets):
    """Case 2's servo-hydraulic virtual lab (with ``sets``) and its exact model, written as a plant file in
    ``folder``: (path, plant, setup, experimental setup)."""
    sc = load(CASE2, ['hybrid.actuator="servo_hydraulic"', *sets])
    setup, cfg = sc.to_setup(), HybridConfig.from_scenario(sc)
    xs = experimental_setup(setup, cfg, sc.path)
    plant = servo_model(virtual_lab(setup, cfg, xs).plant)
    plant.excitation["f_max_hz"] = 100.0
    plant.save(folder / "plant.json")
    return folder / "plant.json", plant, setup, xs


@pytest.fixture(scope="module")
def case2(tmp_path_factory):
    """Case 2's servo-hydraulic virtual lab and its exact model, written as a plant file."""
    return lab_model(tmp_path_factory.mktemp("plant"))


def prepared(case2, *sets, times=4):
    from vbcs_mb.hybrid import prepare as prepare_module

    prepare_module.TIMES = times  # 4: a shortened check for the tests (the specimen over span 1 among them)
    path, _, _, _ = case2
    sc = load(CASE2, ['hybrid.actuator="servo_hydraulic"', f'hybrid.plant_file="{path}"', *sets])
    setup, cfg = sc.to_setup(), HybridConfig.from_scenario(sc)
    xs = experimental_setup(setup, cfg, sc.path)
    n = len(xs.actuators)

    def nothing_moves():
        raise AssertionError("the loop check must not open the site")

    return prepare(sc, setup, cfg, xs, nothing_moves, lambda d: LoopController(n, cfg, setup.dt, 14.29e-3, d),
                   limits(cfg))


def test_the_notch_sits_on_the_identified_mode(case2):
    _, plant, setup, _ = case2
    notches = design_module.notches_for(plant, 6.0, setup.dt)
    # Case 2's loaded mode: a bogie on its primary springs in series with the oil columns, 26.28 Hz, 1.6 %
    assert [f0 for f0, _ in notches] == [26.278, 39.909]
    bl = BandLimited(lambda f: 1.0 / plant.own(f), setup.dt, 6.0, notches=notches)
    # the notch's zeros are on the unit circle at f0: the correction Q F N vanishes there, H = 1
    assert abs(bl.response(np.array([26.278]))[0] - 1.0) < 1e-9
    assert abs(bl.response(np.array([26.278 * 1.15]))[0] - 1.0) > 0.2  # and acts only near it


def test_the_frozen_loop_grows_where_the_test_stopped(case2):
    """Eq. 15's inverse at 6 Hz with no notch: the frozen loop (the specimen on span 1) grows at 11 1/s at
    26.6 Hz; the test itself stops at 2.11 s on a 26 Hz oscillation (docs/actuator-csi.md)."""
    _, plant, setup, xs = case2
    from vbcs_mb.hybrid.compensators import Inverse

    sub = FrozenSubstructure(setup, xs)
    bl = BandLimited(Inverse(1.5, 210.0, 5e-4, setup.dt).response, setup.dt, 6.0)
    g, hz = growth(closed_loop(sub, 1.6, plant, *compensator_tf(bl)), setup.dt)
    assert g == pytest.approx(11.06, rel=0.02) and hz == pytest.approx(26.55, abs=0.2)
    notched = BandLimited(Inverse(1.5, 210.0, 5e-4, setup.dt).response, setup.dt, 6.0, notches=((26.278, 3.0),))
    assert growth(closed_loop(sub, 1.6, plant, *compensator_tf(notched)), setup.dt)[0] < 5.0


def test_the_loop_check_refuses_the_6_hz_band_without_notch(case2):
    with pytest.raises(LoopRefused, match=(
            r"^loop check: the compensated loop grows at [0-9.]+ 1/s at 2[67][.0-9]* Hz \(vehicle at t = [0-9.]+ s\), "
            r"amplifying a disturbance [0-9.e+]+ times over the crossing, more than hybrid.loop_limit = 400: "
            r"nothing was sent; let the design choose band and notches \(hybrid.compensation_design = \"plant\"\), "
            r"or lower hybrid.compensation_band_hz$")):
        prepared(case2, 'hybrid.compensation_design="eq15"', 'hybrid.loop_check="nominal"')


def test_the_design_passes_its_own_check(case2):
    p = prepared(case2, 'hybrid.loop_check="nominal"')
    d = p.design
    assert 0 < d.band <= 6.0 and [f0 for f0, _ in d.notches][:1] == [26.278]
    assert p.check["worst"]["amplification"] <= 1000
    assert d.j2 < d.j2_none  # Case 2's target (the bridge's deflection) is inside the band: compensation helps


def test_the_default_identifies_designs_checks_and_lands_case1_within_1_percent(tmp_path):
    """Case 1 under the servo-hydraulic actuator with the scenario's defaults, nothing tuned: identified,
    designed (6 Hz: the sprung mass' mode lies inside the band, nothing to notch; the roughness' preview up
    to 60 Hz above it), checked, run: the structure within 1 % and the tracking better than none's."""
    from vbcs_mb import api

    s = api.hybrid(load(CASE1, ['hybrid.actuator="servo_hydraulic"', "hybrid.identify_period=0.5"]),
                   out=tmp_path / "t").summary
    h = s["hybrid"]
    assert h["compensation"] == "inverse" and h["design"]["band_hz"] == 6.0 and h["design"]["notches"] == []
    assert h["loop_check"]["worst"]["amplification"] < 10  # Case 1's loop barely grows (1.2 measured)
    assert s["metrics"]["span1.mid.disp"]["rmsd"] < 0.01  # measured 0.35 % (0.50 % without the preview)
    assert h["design"]["preview_hz"] == 60.0  # ||h_r||_1 5.35; 80 Hz has 6.57 > 6
    # J2 measured 11.5 % (35.5 % uncompensated, 37.9 % predicted for none)
    assert s["criteria"]["actuators"]["act1"]["J2"] < 0.5 * h["design"]["predicted_J2_none"]
    assert (tmp_path / "t/identify/plant.json").is_file() and (tmp_path / "t/identify/commands.csv").is_file()



DRAW7 = ("hybrid.servo_leakage=8.86467246995929e-13", "hybrid.servo_valve_time=0.0016124631749261352",
         "vehicle.k_p=11740039.225720424")  # Case 2's --perturb draw 7 (seed 0): near the [perturb] box's worst corner


@pytest.fixture(scope="module")
def draw7(tmp_path_factory):
    """Draw 7's servo-hydraulic lab and its exact model, as a plant file (what the draw identified: 0.33 % off)."""
    return lab_model(tmp_path_factory.mktemp("draw7"), *DRAW7)


def designed_band(plant, setup, band):
    """The design's compensator of ``band`` Hz on ``plant`` (design.py steps 1-2)."""
    from vbcs_mb.hybrid.bandlimit import TAPS, band_lowpass, fit_taps

    notches = design_module.notches_for(plant, band, setup.dt)
    q = fit_taps(lambda x: 1.0 / plant.own(x), band, setup.dt, band_lowpass(band, setup.dt, notches=notches).sos, TAPS)
    return BandLimited(None, setup.dt, band, notches=notches, weights=q)


def test_the_band_that_lifted_a_wheel_grows_fastest_at_the_mode_that_lifted_it(draw7):
    """Draw 7 at 6 Hz grew a 26.6 Hz oscillation of the actuators' forces to 33 kN and lifted a wheel at
    4.009 s; at 4 Hz (12 kN) and uncompensated (8 kN) it ran. Frozen with the specimen where the loop is
    liveliest (t = 3.79 s, the 10-position check's), the loop grows at 3.86, 2.96 and 2.63 1/s, at 26.8 Hz."""
    from vbcs_mb.scenario.schema import SECTIONS

    _, plant, setup, xs = draw7
    sub = FrozenSubstructure(setup, xs)
    t = crossing_times(sub, 10)[8]
    assert t == pytest.approx(3.795, abs=0.01)
    rates = {}
    for band in (0.0, 4.0, 6.0):
        b, a = compensator_tf(designed_band(plant, setup, band)) if band else (np.ones(1), np.ones(1))
        rates[band], hz = growth(closed_loop(sub, t, plant, b, a), setup.dt)
        assert hz == pytest.approx(26.8, abs=0.3)
    assert rates[0.0] == pytest.approx(2.63, abs=0.05) and rates[4.0] == pytest.approx(2.96, abs=0.05)
    assert rates[6.0] == pytest.approx(3.86, abs=0.05)
    # the limit (measured, docs/actuator-csi.md): above every draw's loop that ran (the liveliest 362, draw 2 at
    # 6 Hz; draw 7 at 4 Hz 278), below the one that lifted a wheel (1241)
    assert 362 < SECTIONS["hybrid"]["loop_limit"].default < 1241


@pytest.mark.skipif(not os.environ.get("VBCS_LOOP_FULL"), reason="the 10-position design and check of draw 7: "
                    "460 s wall at load 12, VBCS_LOOP_FULL=1")
def test_the_limit_refuses_the_band_that_lifted_a_wheel_and_keeps_the_one_that_ran(draw7):
    """Draw 7's own lab, checked nominally as every --perturb draw is, at the check's own 10 positions: the
    6 Hz band amplifies 1.24e3 over the crossing and is refused; the design runs a narrower band within the
    limit (4 Hz: 278)."""
    from vbcs_mb.scenario.schema import SECTIONS

    p = prepared(draw7, *DRAW7, 'hybrid.loop_check="nominal"', times=10)
    rows = {r["band_hz"]: r for r in p.design.table}
    assert np.exp(rows[6.0]["loop_amplification"]) == pytest.approx(1231, rel=0.02)
    assert not rows[6.0]["accepted"] and p.design.band == 4.0
    assert p.check["worst"]["amplification"] <= SECTIONS["hybrid"]["loop_limit"].default
