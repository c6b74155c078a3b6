"""The contact law in the Exudyn engine (vbcs_mb/engines/exudyn_contact.py): the staggered exchange and the
monolithic mode (unilateral connectors solved in Exudyn's Newton iteration) give the hand-coded engine's
flights on Case 1 over class D at 300 km/h, with no tension, within 2 % car-body RMSD (the lift-off case the contact law was built for),
and stay the linear exchange while every wheel is on the rail."""

import numpy as np
import pytest

pytest.importorskip("exudyn")

from vbcs_mb.engines import make_engine  # noqa: E402
from vbcs_mb.metrics import rmsd  # noqa: E402
from vbcs_mb.run import simulate  # noqa: E402
from vbcs_mb.scenario.loader import load  # noqa: E402

LIFT_OFF = ['roughness.class="D"', "run.speed_kmh=300", "run.dt=0.0009"]  # Exudyn's accuracy check refuses 1 ms


def run(engine, sets):
    e = make_engine(engine, load("scenarios/case1.toml", sets).to_setup())
    try:
        return simulate(e)
    finally:
        e.close()


@pytest.fixture(scope="module")
def handcoded():
    return run("handcoded", LIFT_OFF)


@pytest.mark.parametrize("mode", ["staggered", "monolithic"])
def test_both_modes_fly_the_handcoded_flights_without_tension(handcoded, mode):
    r = run("exudyn", LIFT_OFF + [f'exudyn.contact="{mode}"'])
    s, h = r.summary, handcoded.summary
    assert s["status"] == "complete" and s["contact_law"] == "unilateral"
    assert min(r["contact1.force"]) >= -1.0 and s["contact_force_min"] >= -1.0  # no tension, within 1 N
    assert s["separations"] == h["separations"] == 4
    ours, theirs = np.array(s["wheels"]["contact1"]["flights"]), np.array(h["wheels"]["contact1"]["flights"])
    assert np.abs(ours[:, :2] - theirs[:, :2]).max() < 2e-5  # s: separations and landings
    assert s["airborne_time"] == pytest.approx(h["airborne_time"], abs=1e-4)
    assert rmsd(r["car1.body.disp"], handcoded["car1.body.disp"]) < 0.02  # within 2 %, the acceptance bound
    # measured 0.055 % (both modes; 0.011 % when the hand-coded engine kept modes to 1 / (4 dt), 278 Hz: the static
    # rule keeps 43 Hz, and both engines see the roughness averaged over a step's travel)
    assert rmsd(r["car1.body.disp"], handcoded["car1.body.disp"]) < 1e-3


def test_the_modes_agree_with_the_linear_exchange_while_the_wheel_stays_on():
    a = run("exudyn", ['contact.law="linear"'])
    b = run("exudyn", ['exudyn.contact="monolithic"'])
    assert b.summary["separations"] == 0
    for name in ("span1.mid.disp", "car1.body.disp", "contact1.force"):
        assert np.max(np.abs(a[name] - b[name])) <= 1e-6 * np.max(np.abs(a[name])), name


def test_a_linear_exchange_that_pulls_says_so():
    r = run("exudyn", LIFT_OFF + ['contact.law="linear"'])
    assert r.summary["contact_force_min"] < -4e4 and "not physical" in r.summary["warnings"][0]
