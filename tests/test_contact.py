"""The wheel-rail contact law (vbcs_mb/engines/contact.py) in the hand-coded engine: a unilateral
contact is the linear one, bit for bit, while every wheel stays on the rail; a wheel off the rail
flies a parabola and lands where it meets the track; lift-off and landing agree with the
event-located independent reference (tests/flight_reference.py), converging at second order
(central differences, Newmark) with contacts opening and closing; a quarter car on a harmonic
profile keeps contact below the analytic lift-off amplitude and loses it once a period above."""

from dataclasses import replace

import numpy as np
import pytest
from conftest import defaults

from vbcs_mb.bridge.spec import BridgeSpec
from vbcs_mb.constants import G
from vbcs_mb.engines import make_engine
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load
from vbcs_mb.setup import Setup

INTEGRATORS = ("central_difference", "cr", "newmark")
STIFF = BridgeSpec(1, 25.0, 2303.0, 1e13)  # f1 = 166 Hz, 2 um under the sprung mass: rigid ground for the vehicle


class Bump:
    """r = h/2 (1 - cos 2 pi (x - x0) / l) on [x0, x0 + l], else 0 (m)."""

    def __init__(self, h, length, x0):
        self.h, self.l, self.x0 = h, length, x0

    def _u(self, x):
        u = (np.asarray(x, dtype=float) - self.x0) / self.l
        return u, (u > 0) & (u < 1)

    def __call__(self, x):
        u, on = self._u(x)
        return np.where(on, 0.5 * self.h * (1 - np.cos(2 * np.pi * u)), 0.0)

    def slope(self, x):
        u, on = self._u(x)
        return np.where(on, np.pi * self.h / self.l * np.sin(2 * np.pi * u), 0.0)

    def bound(self):
        return self.h


class Harmonic:
    """r = a sin(2 pi x / wavelength) (m)."""

    def __init__(self, a, wavelength):
        self.a, self.k = a, 2 * np.pi / wavelength

    def __call__(self, x):
        return self.a * np.sin(self.k * np.asarray(x, dtype=float))

    def slope(self, x):
        return self.a * self.k * np.cos(self.k * np.asarray(x, dtype=float))

    def bound(self):
        return self.a


def sdof(c=0.0):
    p, build = defaults("sdof")
    p["c"] = c
    return build(p)


def bump_setup(integrator, dt, c=3e4, h=0.05, law="unilateral"):
    """The sprung mass at 100 km/h over a 5 cm, 2 m bump on rigid ground: it is thrown off and lands."""
    opts = {"handcoded": {"integrator": integrator, "modal_cutoff_hz": 250.0}}  # the stiff span's first mode only
    return Setup(sdof(c), STIFF, 100 / 3.6, dt, 0.8, Bump(h, 2.0, 5.0), opts, tolerance=100.0, contact_law=law)


def channels(setup):
    r = simulate(make_engine("handcoded", setup))
    return r.channels, r.summary


@pytest.fixture(scope="module")
def bump_reference():
    import flight_reference

    s = bump_setup("central_difference", 1e-3)
    # one mode per span, as the engine keeps at a 250 Hz cut-off: the same bridge, so only the step differs
    return flight_reference.solve(s.vehicle, s.bridge, s.speed, s.profile, np.arange(801) * 1e-3, modes=1)


# ------------------------------------------------------------------ unilateral = linear while on the rail
@pytest.mark.parametrize("integrator", INTEGRATORS)
def test_unilateral_is_the_linear_contact_bit_for_bit_while_every_wheel_stays_on(integrator):
    # Case 1 (the paper's roughness at 100 km/h) and the first second of Case 2: no wheel leaves the rail,
    # so the paper's tables come out the same under either law
    for path, sets in (("scenarios/case1.toml", []), ("scenarios/case2.toml", ["run.t_end=1.0"])):
        runs = {}
        for law in ("linear", "unilateral"):
            s = load(path, sets + [f'contact.law="{law}"', f'handcoded.integrator="{integrator}"']).to_setup()
            runs[law] = channels(s)
        (a, sa), (b, sb) = runs["linear"], runs["unilateral"]
        for name in a:
            assert np.array_equal(a[name], b[name]), (path, name)
        assert sb["separations"] == 0 and sb["contact_force_min"] > 0 and "warnings" not in sb
        assert sa["contact_law"] == "linear" and sb["contact_law"] == "unilateral"


# ------------------------------------------------------------------ a flight
@pytest.mark.parametrize("integrator", ["central_difference", "newmark"])
def test_a_thrown_wheel_flies_a_parabola_and_lands_where_it_meets_the_track(integrator):
    dt = 2.5e-4
    ch, s = channels(bump_setup(integrator, dt, c=0.0, h=0.08))  # undamped: it bounces again 0.3 s later
    w = s["wheels"]["contact1"]
    assert w["separations"] == 2 and w["min_force"] == 0.0 and s["contact_force_min"] == 0.0
    t_off, t_on, x_off, x_on = w["flights"][0]
    assert x_off == pytest.approx(100 / 3.6 * t_off, rel=1e-9) and x_on == pytest.approx(100 / 3.6 * t_on, rel=1e-9)
    t, y, F = ch["t"], ch["car1.body.disp"], ch["contact1.force"]
    fly = (t > t_off + dt) & (t < t_on - dt)
    assert np.all(F[fly] == 0.0)
    k = np.flatnonzero(fly)
    assert (np.diff(y[k], 2) / dt**2 == pytest.approx(-G, abs=1e-6))  # both schemes are exact for a constant force
    # the parabola through the flight's samples meets the spring's free length above the track at the landing
    p = np.polyfit(t[k] - t_off, y[k], 2)
    delta0 = sdof().body("car1.body").mass * G / 1.595e6  # static compression of the spring (m)
    gap = lambda tt: np.polyval(p, tt - t_off) - np.interp(tt, t, ch["contact1.disp"]) - delta0  # noqa: E731
    tt = np.linspace(t_on - 2 * dt, t_on + 2 * dt, 4001)
    landing = tt[np.argmin(np.abs(gap(tt)))]
    assert landing == pytest.approx(t_on, abs=0.05 * dt)


def test_flights_and_motion_agree_with_the_event_located_reference(bump_reference):
    ref = bump_reference
    (t_off, t_on), = ref["flights"]["contact1"]
    assert t_on - t_off > 0.015  # a flight of 17 ms over the bump
    # body within 0.36 um (central differences), 0.46 um (Newmark), 5.3 um (CR) at dt 0.25 ms; the engines see the
    # bump averaged over a step's travel (vbcs_mb.travel), which the reference does not: sampled at points it
    # would be 0.17, 0.24 and 5.6 um, both second order (1.8, 0.36, 0.078 um at 0.5, 0.25, 0.125 ms averaged);
    # the averaging moves Newmark's landing by 1.05 us
    for integrator, dy, dt_on in (("central_difference", 5e-7, 1e-6), ("newmark", 6e-7, 1.5e-6), ("cr", 6e-6, 1e-5)):
        ch, s = channels(bump_setup(integrator, 2.5e-4))
        (off, on, _, _), = s["wheels"]["contact1"]["flights"]
        assert abs(off - t_off) < dt_on and abs(on - t_on) < dt_on, integrator
        assert np.max(np.abs(ch["car1.body.disp"][::4] - ref["car1.body.disp"])) < dy, integrator
        assert s["airborne_time"] == pytest.approx(on - off) == s["longest_flight"]
        assert np.min(ch["contact1.force"]) == 0.0 and np.min(ref["contact1.force"]) == 0.0


def slope(dts, errors) -> float:
    return float(np.polyfit(np.log(dts), np.log(errors), 1)[0])


@pytest.mark.parametrize("integrator, order", [("central_difference", 1.8), ("newmark", 1.8), ("cr", 0.8)])
def test_second_order_with_contacts_opening_and_closing(bump_reference, integrator, order):
    # the damped landing is a jump of the contact force; the step force locates it within the step. Chen-Ricles'
    # velocity update is first order under a jump (it uses the start's acceleration only)
    ref = bump_reference
    (t_off, t_on), = ref["flights"]["contact1"]
    dts = np.array([1e-3, 5e-4, 2.5e-4, 1.25e-4])
    e_y, e_t = [], []
    for dt in dts:
        ch, s = channels(bump_setup(integrator, dt))
        (off, on, _, _), = s["wheels"]["contact1"]["flights"]
        e_y.append(np.max(np.abs(ch["car1.body.disp"][:: int(round(1e-3 / dt))] - ref["car1.body.disp"])))
        e_t.append(max(abs(off - t_off), abs(on - t_on)))
    assert slope(dts, e_y) > order and slope(dts, e_t) > order, (e_y, e_t)
    assert e_t[-1] < 0.05 * dts[-1]  # the events are found well within a step, not rounded to one


# ------------------------------------------------------------------ the quarter car's lift-off amplitude
def quarter_car(c_s=4e4):
    from vbcs_mb.vehicle.models import find_model, model_dirs

    model = find_model("quarter_car", model_dirs("scenarios/case1.toml"))
    p = {k: v.default for k, v in model.parameters.items()}
    p["c_suspension"] = c_s
    return model.vehicle(p), p


def lift_off_amplitude(p, omega):
    """The amplitude a* of r = a sin(omega t) at which the steady tyre force's dip reaches the static load:
    the 2-DOF base-excited response, |F_dyn| = |(k_t + i w c_t) (a - Y_w)| = (m_b + m_w) g at a = a*."""
    mb, mw, ks, cs, kt, ct = (p[k] for k in ("body_mass", "wheel_mass", "k_suspension", "c_suspension", "k_tyre",
                                             "c_tyre"))
    w = omega
    A = np.array([[-w * w * mb + 1j * w * cs + ks, -(1j * w * cs + ks)],
                  [-(1j * w * cs + ks), -w * w * mw + 1j * w * (cs + ct) + ks + kt]])
    Y = np.linalg.solve(A, np.array([0.0, kt + 1j * w * ct]))
    f = abs((kt + 1j * w * ct) * (1 - Y[1]))  # tyre force per metre of amplitude
    return (mb + mw) * G / f, f


@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_a_quarter_car_loses_contact_once_a_period_above_the_lift_off_amplitude(factor):
    veh, p = quarter_car()
    V, wavelength = 20.0, 2.0  # 10 Hz: between the body (2.8 Hz) and the wheel hop (20 Hz)
    a_star, f = lift_off_amplitude(p, 2 * np.pi * V / wavelength)
    bridge = BridgeSpec(2, 25.0, 2303.0, 1e13)
    s = Setup(veh, bridge, V, 2.5e-4, bridge.length / V, Harmonic(factor * a_star, wavelength),
              {"handcoded": {"integrator": "central_difference", "modal_cutoff_hz": "auto"}}, tolerance=100.0)
    ch, summary = channels(s)
    steady = ch["t"] > 1.5  # the start's transient (the suspension's 22 % damping) is gone by then
    flights = [fl for fl in summary["wheels"]["contact1"]["flights"] if fl[0] > 1.5]
    q0 = (p["body_mass"] + p["wheel_mass"]) * G
    if factor < 1:
        assert not flights
        assert ch["contact1.force"][steady].min() == pytest.approx(q0 - factor * a_star * f, abs=0.002 * q0)
    else:
        periods = (ch["t"][-1] - 1.5) * V / wavelength
        assert len(flights) == pytest.approx(periods, abs=1)
        assert ch["contact1.force"].min() == 0.0


# ------------------------------------------------------------------ the summary and the run's line
def test_the_summary_reports_each_wheels_loss_of_contact_and_a_linear_contact_that_pulls(tmp_path, capsys):
    from vbcs_mb.cli import main

    sets = ["--set", 'roughness.class="D"', "--set", "run.speed_kmh=300"]
    assert main(["run", "scenarios/case1.toml", "--out", str(tmp_path / "u"), *sets]) == 0
    line = capsys.readouterr().out
    assert "CONTACT LOST: 1 wheel(s) left the rail 4 time(s)" in line and "first contact1 at t = 0.28" in line
    import json

    s = json.loads((tmp_path / "u" / "summary.json").read_text())
    w = s["wheels"]["contact1"]
    assert s["contact_law"] == "unilateral" and s["separations"] == w["separations"] == 4
    assert w["min_force"] == s["contact_force_min"] == 0.0 and w["unloading_ratio"] == s["unloading_ratio_max"] == 1.0
    assert 0.07 < w["longest_flight"] == s["longest_flight"] < w["airborne_time"] == s["airborne_time"] < 0.1
    assert [len(f) for f in w["flights"]] == [4] * 4 and "warnings" not in s
    assert main(["run", "scenarios/case1.toml", "--out", str(tmp_path / "l"), *sets, "--set",
                 'contact.law="linear"']) == 0
    out = capsys.readouterr()
    assert "TENSION: 1 wheel(s) pulled the rail (min contact force -44.4 kN)" in out.out
    s = json.loads((tmp_path / "l" / "summary.json").read_text())
    assert s["contact_force_min"] < -4e4 and s["wheels"]["contact1"]["unloading_ratio"] > 1.7
    assert len(s["warnings"]) == 1 and "not physical" in s["warnings"][0] and s["warnings"][0] in out.err


def test_a_moving_force_never_leaves_the_rail():
    p, build = defaults("moving_force")
    s = replace(bump_setup("central_difference", 1e-3), vehicle=build(p))
    _, summary = channels(s)
    assert summary["separations"] == 0 and summary["unloading_ratio_max"] == 0.0
    assert "separations" not in summary["wheels"]["contact1"]  # a force cannot lift off


# ------------------------------------------------------------------ a verified run with lift-off
def test_a_verified_run_with_lift_off_reports_an_error_that_holds():
    # Case 1 on class D at 300 km/h lifts its wheel off 4 times: the channels are not smooth at the touchdowns,
    # but the landings are located within the step (the step force), so step halving still observes second
    # order (measured 1.7-2.4) and the estimate holds: every channel's true error (the same model at a
    # sixteenth of the reported step) within its estimate and the tolerance (measured at 0.25 ms: body 0.015 %
    # true, 0.021 % estimated; the contact force's extremes govern, 0.020 % true, 0.025 % estimated); the
    # unfiltered acceleration peak is measured, not judged (verification.ADVISORY): oscillating between its local
    # maxima, estimated 17 % (0.86 % true), so warned
    import vbcs_mb.api as vb
    import vbcs_mb.verification as vf

    sets = ['roughness.class="D"', "run.speed_kmh=300", "run.tolerance=0.5"]
    sc = vb.load("scenarios/case1.toml", sets)
    r = vb.run(sc)
    v = r.verification
    assert v["status"] == "verified" and v["steps"] == [1e-3, 5e-4, 2.5e-4]
    assert v["governing"]["channel"] == "contact1.force.peak"
    assert r.summary["separations"] == 4 and r.summary["contact_force_min"] == 0.0  # the reported run's flights
    for name in ("span1.mid.disp", "car1.body.disp", "contact1.force_30hz", "contact1.force.peak"):
        assert 1.6 < v["channels"][name]["order"] < 2.5, name
    assert v["governing"]["error"] <= v["tolerance"]
    setup = sc.to_setup()
    h = v["dt_reported"] / 16
    fine = simulate(make_engine("handcoded", replace(setup, dt=h, verify="level")), None, analyse=False)
    n = len(r.t) - 1
    A = vf.reported(setup, r, setup.dt)
    B = vf.compared_run(setup, fine.channels, h, round(setup.dt / h), n)
    for name, d in v["channels"].items():
        true = vf._rel(A[name] - B[name], float(np.linalg.norm(B[name])))
        if vf.advisory(name):  # warned exactly when its estimate is above the tolerance
            assert d["advisory"] and any(name in w for w in r.warnings) == (d["error"] > v["tolerance"]), name
            assert true <= v["tolerance"] or d["error"] > v["tolerance"], (name, true, d)
            continue
        assert true <= d["error"] and true <= v["tolerance"], (name, true, d)
