"""Trains that speed up and brake: the motion law (vbcs_mb/motion.py) in the loader, both engines, the
fast path, a sweep and the hybrid test, against an independent modal solution with the same position law."""

import math

import numpy as np
import pytest
from conftest import ROOT, hybrid, run_engine
from hypothesis import given, settings
from hypothesis import strategies as st

from modal_reference import solve
from vbcs_mb.engines import jit, make_engine
from vbcs_mb.engines.coupling import travel
from vbcs_mb.errors import ScenarioError
from vbcs_mb.metrics import rmsd
from vbcs_mb.motion import Motion
from vbcs_mb.scenario.loader import load, load_text

V100 = 100 / 3.6


def scenario(model="sdof", a=10.0, dt=1e-3, cutoff=300.0):
    """Case 1's span (the defaults), smooth, ``model`` entering at 100 km/h and accelerating at ``a``."""
    return load_text(f'[vehicle]\nmodel = "{model}"\n[run]\nacceleration = {a}\ndt = {dt}\nverify = "off"\n'
                     f"[handcoded]\nmodal_cutoff_hz = {cutoff}\n", "accel.toml")


# --- the law itself -------------------------------------------------------------------------------
@settings(max_examples=200, deadline=None)
@given(st.floats(0.5, 100.0), st.floats(-20.0, 20.0), st.floats(0.0, 20.0))
def test_law_is_the_closed_form_and_the_kernel_evaluates_it_bit_for_bit(v0, a, t):
    m = Motion.accelerating(v0, a)
    t_stop = v0 / -a if a < 0 else math.inf
    tt = min(t, t_stop)
    s, v = v0 * tt + 0.5 * a * tt * tt, max(v0 + a * tt, 0.0)
    assert float(m.position(t)) == pytest.approx(s, rel=1e-12, abs=1e-9)
    assert float(m.speed(t)) == pytest.approx(v, rel=1e-12, abs=1e-9)
    # the compiled kernels' travel() and the Python scalar at() are the same arithmetic as position()
    ks, kv = jit.impl(travel)(m.table(), t)
    assert ks == float(m.position(t)) == m.at(t) and kv == float(m.speed(t))
    if t < t_stop and t > 0:  # the inverse: the time at which the front has travelled s
        assert m.time_at(float(m.position(t))) == pytest.approx(t, rel=1e-9, abs=1e-12)
    if a < 0:
        assert m.rest == pytest.approx((t_stop, v0 * v0 / (-2 * a))) and m.time_at(m.rest[1] * 1.001) == math.inf


@settings(max_examples=100, deadline=None)
@given(st.floats(0.1, 200.0), st.floats(0.0, 100.0))
def test_constant_speed_is_v_t_bit_for_bit(v, t):
    # s(t) = 0 + V (t - 0) + 0: V t exactly, so constant-speed runs keep their results bit for bit
    m = Motion.constant(v)
    assert float(m.position(t)) == v * t == jit.impl(travel)(m.table(), t)[0] == m.at(t)
    assert Motion.accelerating(v, 0.0) == m and m.constant_speed


def test_tabulated_speeds_integrate_to_the_trapezoid():
    m = Motion.tabulated([0.0, 1.0, 3.0], [10.0, 20.0, 0.0])  # up at 10 m/s^2, then down at 10 m/s^2 to rest
    assert float(m.position(1.0)) == 15.0 and float(m.position(3.0)) == 35.0 and m.rest == (3.0, 35.0)
    assert m.speed_range(5.0) == (0.0, 20.0) and float(m.speed(2.0)) == 10.0


# --- the scenario: keys, auto duration and step ----------------------------------------------------
def test_braking_train_that_stops_on_the_bridge_runs_its_tail_at_rest():
    setup = scenario(a=-20.0).to_setup()
    t_stop, s_stop = V100 / 20.0, V100**2 / 40.0  # 1.389 s, 19.29 m: on the 25 m span
    from vbcs_mb.analysis import free_vibration_tail

    assert setup.crossing_time == math.inf and setup.law.rest == pytest.approx((t_stop, s_stop))
    assert setup.t_end == pytest.approx(t_stop + free_vibration_tail(setup.bridge))
    e = make_engine("handcoded", setup)
    d = run_engine(e)
    assert e.contact_positions()[0] == pytest.approx(s_stop, abs=1e-12)  # standing where it stopped
    after = d["t"] > t_stop
    assert np.all(d["car1.x"][after] == d["car1.x"][-1])  # at rest: no creeping, no reversing


def test_auto_step_and_prechecks_use_the_highest_speed():
    sc = scenario(a=10.0, dt='"auto"')
    setup = sc.to_setup()
    v_max = V100 + 10.0 * setup.t_end  # accelerating all the way
    assert setup.v_max == pytest.approx(v_max) and v_max > 1.35 * V100
    assert setup.dt == 1.0 / (10.0 * setup.v_max * sc["roughness.n_upper"])  # paper Eq. (13) at v_max
    # the crossing ends when the front has travelled the 25 m span: 25 = v0 t + 5 t^2
    assert setup.crossing_time == pytest.approx((-V100 + math.sqrt(V100**2 + 2 * 10.0 * 25.0)) / 10.0)


def test_acceleration_is_a_checked_key():
    with pytest.raises(ScenarioError, match=r"run.acceleration: expected a number in m/s\^2, got 'fast'"):
        scenario(a='"fast"')
    with pytest.raises(ScenarioError, match="run.acceleration: expected a finite number"):
        scenario(a="inf")


# --- both engines against the independent solution -------------------------------------------------
@pytest.fixture(scope="module")
def sdof_runs():
    """The sprung mass of Case 1 accelerating at 10 m/s^2 from the bridge entry, in both engines, and the
    modal reference with the same position law (8 modes: the engine keeps the 7 below its 300 Hz cut-off)."""
    setup = scenario(a=10.0).to_setup()
    runs = {e: run_engine(make_engine(e, setup)) for e in ("handcoded", "exudyn")}
    ref = solve(setup.vehicle, setup.bridge, setup.speed, None, runs["handcoded"]["t"], modes=8, accel=10.0)
    return setup, runs, ref


@pytest.mark.parametrize("engine", ["handcoded", "exudyn"])
def test_sprung_mass_at_10_m_s2_matches_the_modal_solution(sdof_runs, engine):
    setup, runs, ref = sdof_runs
    d = runs[engine]
    assert np.max(np.abs(d["car1.x"] - ref["car1.x"])) < 1e-12  # car{k}.x follows the prescribed motion exactly
    assert rmsd(d["span1.mid.disp"], ref["span1.mid.disp"]) < 1e-3
    assert rmsd(d["car1.body.disp"], ref["car1.body.disp"]) < 2e-3
    # the summary's quantity the run reports: its tolerance (2 %) is far above this
    assert abs(d["span1.mid.disp"].min() / ref["span1.mid.disp"].min() - 1) < 1e-3


def test_the_two_engines_agree_under_acceleration(sdof_runs):
    _, runs, _ = sdof_runs
    assert rmsd(runs["exudyn"]["span1.mid.disp"], runs["handcoded"]["span1.mid.disp"]) < 1e-3


def test_moving_force_under_constant_acceleration_matches_the_modal_solution():
    setup = scenario("moving_force", a=10.0).to_setup()
    d = run_engine(make_engine("handcoded", setup))
    ref = solve(setup.vehicle, setup.bridge, setup.speed, None, d["t"], modes=8, accel=10.0)
    assert rmsd(d["span1.mid.disp"], ref["span1.mid.disp"]) < 1e-3
    # the fast path (exact modal oscillators under the same law) agrees too
    from vbcs_mb.sweep.fast import series

    fast = series(setup)
    assert rmsd(fast["span1.mid.disp"], ref["span1.mid.disp"]) < 1e-3


def test_step_refinement_converges_at_second_order():
    """Central differences at 2, 1 and 0.5 ms (the same modes): the observed order of the midspan history."""
    runs = {dt: run_engine(make_engine("handcoded", scenario(a=10.0, dt=dt, cutoff=100.0).to_setup()))
            for dt in (2e-3, 1e-3, 5e-4)}
    u = [runs[dt]["span1.mid.disp"][:: int(round(2e-3 / dt))] for dt in (2e-3, 1e-3, 5e-4)]
    n = min(map(len, u))  # t_end rounds to whole steps: the common samples t = 2k ms
    u = [x[:n] for x in u]
    order = math.log2(np.linalg.norm(u[0] - u[1]) / np.linalg.norm(u[1] - u[2]))
    assert 1.5 < order < 2.5, order


# --- the shipped scenario, the summary, a sweep and the hybrid test -------------------------------
def test_braking_scenario_summary_records_the_speed_range(tmp_path):
    from vbcs_mb.compose import run_scenario

    sc = load(ROOT / "scenarios/braking.toml", ["run.verify=\"off\""])
    res, _ = run_scenario(sc, out=tmp_path)
    m = res.summary["motion"]
    assert res.summary["status"] == "complete" and m["law"] == "constant acceleration"
    a, v0 = sc["run.acceleration"], sc["run.speed_kmh"]
    assert m["speed_max_kmh"] == pytest.approx(v0) and m["acceleration"] == a
    assert m["speed_min_kmh"] == pytest.approx(v0 + 3.6 * a * res.summary["t_end"]) and m["speed_min_kmh"] > 0


def test_sweep_over_acceleration(tmp_path):
    from vbcs_mb.sweep.core import plan, run_sweep

    pl = plan(ROOT / "scenarios/case1.toml", [("run.acceleration", [-3.0, 10.0])],
              overrides=["bridge.elements_per_span=10", 'run.verify="off"'], out=tmp_path)
    res = run_sweep(pl, workers=0, progress=False)
    assert res.executed == 2 and res.failed == 0
    import json

    ms = [json.loads((pl.out / "runs" / p.id / "summary.json").read_text())["motion"] for p in pl.points]
    assert [m["acceleration"] for m in ms] == [-3.0, 10.0]
    assert ms[0]["speed_max_kmh"] == pytest.approx(100.0) and ms[1]["speed_min_kmh"] == pytest.approx(100.0)


def test_hybrid_test_of_an_accelerating_carriage(tmp_path):
    s = hybrid(ROOT / "scenarios/case1.toml", ["run.acceleration=10.0"], "handcoded", tmp_path,
               compensation="inverse")
    assert s["status"] == "complete" and s["motion"]["speed_max_kmh"] > 139.0
    assert s["metrics"]["span1.mid.disp"]["rmsd"] < 0.01  # as at constant speed (tests/test_hybrid.py)


# --- run.speed_profile: any other history, as a table t,v ------------------------------------------
def profile_scenario(tmp_path, rows, extra=""):
    (tmp_path / "speeds.csv").write_text("t,v\n" + "".join(f"{t!r},{v!r}\n" for t, v in rows))
    path = tmp_path / "p.toml"
    path.write_text(f'[vehicle]\nmodel = "sdof"\n[run]\nspeed_profile = "speeds.csv"\nverify = "off"\n{extra}')
    return load(path)


def test_a_profile_of_constant_acceleration_is_run_acceleration_bit_for_bit(tmp_path):
    # one interval from 100 km/h at +10 m/s^2 for 2 s (longer than the run): the same segment, the same numbers
    sc = profile_scenario(tmp_path, [(0.0, V100), (2.0, V100 + 20.0)])
    a = scenario(a=10.0, cutoff='"auto"').to_setup()
    p = sc.to_setup()
    assert p.t_end == a.t_end < 2.0 and p.speed == a.speed
    da, dp = run_engine(make_engine("handcoded", a)), run_engine(make_engine("handcoded", p))
    assert all(np.array_equal(da[k], dp[k]) for k in da)


def test_a_train_starting_from_rest_on_the_bridge(tmp_path):
    sc = profile_scenario(tmp_path, [(0.0, 0.0), (3.0, 15.0)])  # 0 -> 54 km/h in 3 s, then on at 54 km/h
    setup = sc.to_setup()
    assert setup.speed == 0.0 and setup.crossing_time == pytest.approx(3.0 + (25.0 - 22.5) / 15.0)
    from vbcs_mb.compose import run_scenario

    res, _ = run_scenario(sc, out=tmp_path / "r")
    m = res.summary["motion"]
    assert res.summary["status"] == "complete" and m["law"] == "tabulated"
    assert (m["speed_min_kmh"], m["speed_max_kmh"]) == (0.0, pytest.approx(54.0))
    assert res.summary["peaks"]["span1.mid.disp"] > 2.2e-3  # the static 2.206 mm, and a little more


@pytest.mark.parametrize("rows, extra, message", [
    ([(0.0, 20.0), (1.0, -1.0)], "", r"line 3: expected a speed >= 0 m/s, got -1 at t = 1 s \(a train brakes to rest"),
    ([(0.5, 20.0), (1.0, 20.0)], "", r"line 2: the first row must be at t = 0 \(the front contact's entry\), got 0.5 s"),
    ([(0.0, 20.0), (0.0, 20.0)], "", "line 3: t must be strictly increasing, got 0 s after 0 s"),
    ([(0.0, 0.0), (1.0, 0.0)], "", r"expected a speed above 0 somewhere \(the train never moves\)"),
    ([(0.0, 20.0), (1.0, 20.0)], "acceleration = -3.0\n", r"run.acceleration: expected it unset \(0\) with run.speed_profile .*, got -3$"),
    ([(0.0, 20.0), (1.0, 20.0)], "speed_kmh = 80.0\n", r"run.speed_kmh: expected it unset \(100\) with run.speed_profile .*, got 80$"),
])
def test_a_bad_profile_is_refused_in_one_line(tmp_path, rows, extra, message):
    with pytest.raises(ScenarioError, match=message) as e:
        profile_scenario(tmp_path, rows, extra).to_setup()
    assert "\n" not in str(e.value) and "run." in str(e.value)


def test_a_profile_survives_the_round_trip_through_toml(tmp_path):
    # api/Dask workers write a scenario's resolved values (every key) elsewhere: the profile's path becomes absolute
    from vbcs_mb.scenario.loader import to_toml

    sc = profile_scenario(tmp_path, [(0.0, 20.0), (1.0, 10.0)])
    again = load_text(to_toml(sc), tmp_path / "elsewhere" / "x.toml")
    assert again.to_setup().law == sc.to_setup().law


def test_a_missing_profile_is_refused(tmp_path):
    (tmp_path / "p.toml").write_text('[run]\nspeed_profile = "nowhere.csv"\n')
    with pytest.raises(ScenarioError, match="run.speed_profile: file not found: .*nowhere.csv"):
        load(tmp_path / "p.toml")


def test_trailing_carriages_feel_the_braking_in_both_engines():
    # the leader follows the law exactly; the others are pushed forward through the couplers by their own
    # inertia (the hand-coded engine's d'Alembert -m a on their deviation DOFs, Exudyn's absolute coordinates)
    sc = load(ROOT / "scenarios/case2.toml", ["run.t_end=0.6", "run.acceleration=-3.0", "bridge.elements_per_span=10"],
              {"run.verify": "off"})
    setup = sc.to_setup()
    d = {e: run_engine(make_engine(e, setup)) for e in ("handcoded", "exudyn")}
    dev = {e: {k: d[e][f"car{k}.x"] - d[e][f"car{k}.x"][0] - setup.law.position(d[e]["t"]) for k in (1, 2, 5)}
           for e in d}
    for e in d:
        assert np.max(np.abs(dev[e][1])) < 1e-9
        assert dev[e][5][-1] > dev[e][2][-1] > 5e-3  # centimetres forward, the last carriage the most
    for k in (2, 5):
        assert dev["handcoded"][k][-1] == pytest.approx(dev["exudyn"][k][-1], rel=0.01)
