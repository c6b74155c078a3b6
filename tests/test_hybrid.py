"""The substructured hybrid test: the paper's findings, the actuator record, sites, interlocks."""

import threading
import time

import numpy as np
import pytest
from conftest import ROOT, hybrid

from vbcs_mb.errors import VbcsError
from vbcs_mb.hybrid.experiment import lab_site
from vbcs_mb.hybrid.lab.actuator import ActuatorModel
from vbcs_mb.metrics import tracking
from vbcs_mb.output import read_timeseries
from vbcs_mb.scenario.loader import load

CASE1, CASE2 = ROOT / "scenarios/case1.toml", ROOT / "scenarios/case2.toml"


@pytest.fixture(scope="module")
def case1_runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("case1")
    stations = ['output.stations=["support1", "span1@0.5"]']  # on one run: the default output is bit for bit the same
    return {c: (hybrid(CASE1, stations if c == "none" else [], "handcoded", out / c, compensation=c), out / c)
            for c in ("none", "inverse")}


def test_the_numerical_side_reports_the_stations(case1_runs):
    """The numerical substructure is the hand-coded engine: output.stations come with it, in the test and its
    reference, the specimen's measured (fed back) forces in the reaction."""
    s, out = case1_runs["none"]
    assert set(s["stations"]) == {"support1", "span1@0.5"}
    for folder in (out, out / "reference"):
        header = (folder / "timeseries.csv").read_text().splitlines()[0].split(",")
        assert header[4:9] == ["support1.R", "span1@0.5.disp", "span1@0.5.vel", "span1@0.5.acc", "span1@0.5.M"]
    # the sprung mass's weight, measured by the specimen and fed back, stands on the entry support as it arrives
    assert s["stations"]["support1"]["R_30hz_max"] == pytest.approx(5750 * 9.81, rel=0.05)


def test_uncompensated_error_is_the_actuator_lag(case1_runs, tmp_path):
    s, _ = case1_runs["none"]
    assert s["metrics"]["span1.mid.disp"]["rmsd"] > 0.01  # uncompensated: percent-level error (paper: 1.67 %)
    # the roughness' content up to 79 Hz sees less phase delay than the low-frequency lag: 8-15 ms
    assert 8.0 < s["tracking"]["act1"]["J1_ms"] < 15.0
    # on a smooth road (content below ~10 Hz) the lag is the actuator's 2 xi / w + tau - dt/2 = 14.3 ms
    smooth = hybrid(CASE1, ['roughness.class="none"'], "handcoded", tmp_path, reference=False, compensation="none")
    assert smooth["tracking"]["act1"]["J1_ms"] == pytest.approx(14.3, abs=0.7)


def test_inverse_compensation_case1_under_1_percent(case1_runs, tmp_path):
    s, out = case1_runs["inverse"]
    assert s["metrics"]["span1.mid.disp"]["rmsd"] < 0.01  # the target
    # band-limited (docs/actuators.md), the lag is compensated inside the band only: on the content below 5 Hz
    # (both signals zero-phase low-passed) the measured lag is 1.9 ms, where uncompensated it is 14.0 ms; the
    # 3-tap fit leaves 0.6-2.5 ms of phase delay at 0.5-4 Hz (docs/actuators.md), so 0.5-3 ms
    from scipy import signal

    d = read_timeseries(out / "timeseries.csv")
    sos = signal.butter(4, 5.0, fs=1e3, output="sos")
    low = {k: signal.sosfiltfilt(sos, d[f"act1.{k}"])[100:-100] for k in ("meas", "target")}
    assert 0.5 < tracking(low["meas"], low["target"], 1e-3)["J1_ms"] < 3.0
    # the exact inverse (band 0, beyond the 1 m/s and 250 m/s^2 interlocks: it asks 1.4 m/s, 612 m/s^2) cancels the
    # lag at every frequency
    exact = hybrid(CASE1, ["hybrid.compensation_band_hz=0", "hybrid.velocity_limit=10", "hybrid.acceleration_limit=1e4"],
                   "handcoded", tmp_path,
                   compensation="inverse", reference=False)
    assert abs(exact["tracking"]["act1"]["J1_ms"]) < 0.5


def test_benchmark_criteria_of_a_run(case1_runs):
    from vbcs_mb.metrics import nrms_error, peak_error

    for comp, (s, out) in case1_runs.items():
        c = s["criteria"]
        d, r = read_timeseries(out / "timeseries.csv"), read_timeseries(out / "reference/timeseries.csv")
        n = min(len(d["t"]), len(r["t"]))
        act = c["actuators"]["act1"]
        assert {k: act[k] for k in ("J1_ms", "J2", "J3")} == s["tracking"]["act1"]
        # J4, J5: the lab's displacement against the reference's under the specimen's contact (the summary is
        # computed from the run's arrays, the check from the CSV's 10 significant digits: 1e-7 relative)
        assert act["J4"] == pytest.approx(nrms_error(d["act1.meas"][:n], r["contact1.disp"][:n]), rel=1e-7)
        assert act["J5"] == pytest.approx(peak_error(d["act1.meas"][:n], r["contact1.disp"][:n]), rel=1e-7)
        mid = c["numerical"]["span1.mid.disp"]
        assert mid["peak"] == pytest.approx(peak_error(d["span1.mid.disp"][:n], r["span1.mid.disp"][:n]), rel=1e-7)
    # band-limited inverse compensation (docs/actuators.md) lands the structure within 1 % of the
    # reference and cuts the peak errors (J3, J5), but passes the roughness' content above its 6 Hz band
    # uncompensated, so the broadband tracking errors J2 and J4 stay at the uncompensated level (measured 39 / 35 %)
    inv, none = (case1_runs[c][0]["criteria"]["actuators"]["act1"] for c in ("inverse", "none"))
    assert case1_runs["inverse"][0]["metrics"]["span1.mid.disp"]["rmsd"] < 0.01
    assert inv["J3"] < none["J3"] and inv["J5"] < none["J5"]
    assert 0.8 < inv["J4"] / none["J4"] < 1.3


def test_recorded_measurement_is_eq15_of_the_command(case1_runs):
    _, out = case1_runs["none"]
    d = read_timeseries(out / "timeseries.csv")
    act = ActuatorModel(1.5, 210.0, 0.0005, 1e-3, 1)
    act.reset(np.array([d["act1.meas"][0]]))
    replay = np.array([act.step(np.array([c]))[0] for c in d["act1.cmd"][1:]])
    # the CSV keeps 10 significant digits: agreement to 1e-9 of the signal's scale
    np.testing.assert_allclose(replay, d["act1.meas"][1:], rtol=0, atol=1e-9 * np.max(np.abs(d["act1.meas"])))


def test_case2_every_table6_channel_under_5_percent(tmp_path):
    s = hybrid(CASE2, [], "handcoded", tmp_path, compensation="inverse")
    for ch in ("span1.mid.disp", "contact33.disp", "car3.body.disp", "car3.bogie1.disp"):
        assert s["metrics"][ch]["rmsd"] < 0.05, (ch, s["metrics"][ch])
    assert len(s["hybrid"]["actuators"]) == 10  # 8 vertical (two wheels each) + 2 horizontal


def test_layout_error_vanishes_with_one_actuator_per_wheel(tmp_path):
    # with a near-ideal actuator and one actuator per wheel the hybrid loop reproduces the reference
    s = hybrid(CASE2, ["hybrid.actuator_tau=0", "hybrid.actuator_w=20000", "hybrid.actuator_xi=0.8",
                       "hybrid.contacts_per_actuator=1", "run.t_end=1.5"], "handcoded", tmp_path)
    assert s["metrics"]["span2.mid.disp"]["rmsd"] < 1e-4


def test_udp_lab_gives_the_local_result(tmp_path):
    from vbcs_mb.hybrid.link.labserver import LabServer

    sets = ["run.t_end=0.3", "hybrid.step_timeout=0.5"]
    local = hybrid(CASE1, sets, "handcoded", tmp_path / "local", reference=False)
    scenario = load(CASE1, sets)
    with LabServer(lambda: lab_site(scenario)) as lab:
        remote = hybrid(CASE1, sets, "handcoded", tmp_path / "udp", site_url=lab.url, reference=False)
    assert remote["hybrid"]["link"]["held"] == 0
    a, b = read_timeseries(tmp_path / "local/timeseries.csv"), read_timeseries(tmp_path / "udp/timeseries.csv")
    # the local site adds the virtual specimen's own channels (car1.body.disp); everything else is bit-identical
    assert set(a) - set(b) == {"car1.body.disp"} and local["steps"] == remote["steps"] == 300
    for ch in b:
        np.testing.assert_array_equal(a[ch], b[ch], err_msg=ch)


def test_unreachable_lab_is_reported_before_the_start(tmp_path):
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, ["run.t_end=0.1"], "handcoded", tmp_path, site_url="udp://127.0.0.1:9", reference=False)
    assert "127.0.0.1:9" in str(e.value)
    assert not (tmp_path / "timeseries.csv").exists()


def test_realtime_reports_latency(tmp_path):
    s = hybrid(CASE1, ["run.t_end=0.2"], "handcoded", tmp_path, realtime=True, reference=False)
    r = s["timing"]["realtime"]
    assert {"dt", "steps", "overruns", "latency_p50_us", "latency_p99_us", "latency_max_us"} <= set(r)
    assert r["steps"] == 200 and 0 < r["latency_p50_us"] <= r["latency_p99_us"] <= r["latency_max_us"]
    assert s["timing"]["wall_time_total"] >= 0.2  # paced: at least the simulated time
    # what was paced and how late; no real-time factor from compute time alone (a paced run reported 2.46)
    assert set(s["timing"]) == {"wall_time_total", "realtime"}
    assert r["elapsed_s"] >= 0.199 and r["pace"] == pytest.approx(0.2 / r["elapsed_s"])
    assert 0 <= r["overrun_fraction"] == r["overruns"] / 200 and r["late_max_ms"] >= 0
    assert (r["overruns"] == 0) == (r["late_max_ms"] == 0)
    assert r["safe_ramp"]["steps"] == s["hybrid"]["safe_ramp"]["steps"] and "overruns" in r["safe_ramp"]
    assert r["start_ramp"]["steps"] == 0 and "lab_round_trip" not in r  # the local site: on the track, no link


@pytest.mark.parametrize("sets, reason", [
    (["hybrid.stroke_limit=1e-4"], "exceeds the stroke limit 0.0001 m"),
    (["hybrid.velocity_limit=0.01", 'hybrid.compensation="inverse"'], "exceeds the velocity limit 0.01 m/s"),
    (["hybrid.force_limit=100"], "from its start value"),
])
def test_interlocks_stop_safely_with_data_kept(tmp_path, sets, reason):
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, sets, "handcoded", tmp_path, reference=False)
    assert "hybrid test stopped safely: interlock at t = " in str(e.value) and reason in str(e.value)
    import json

    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "interrupted" and reason in s["reason"]
    d = read_timeseries(tmp_path / "timeseries.csv")
    assert len(d["t"]) == s["steps"] + 1 and s["steps"] < 1209


def test_non_finite_measurement_stops_the_test(tmp_path, monkeypatch):
    from vbcs_mb.hybrid.lab import specimen

    real = specimen.VehicleSpecimen.measure
    calls = {"n": 0}

    def broken(self):
        calls["n"] += 1
        d, f = real(self)
        return (d, f * np.nan) if calls["n"] > 50 else (d, f)

    monkeypatch.setattr(specimen.VehicleSpecimen, "measure", broken)
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, [], "handcoded", tmp_path, reference=False)
    assert "act1 measured force is not finite" in str(e.value)


def test_lost_link_stops_safely(tmp_path):
    from vbcs_mb.hybrid.link.labserver import LabServer

    sets = ["hybrid.step_timeout=0.05", "hybrid.max_hold=3"]
    scenario = load(CASE1, sets)
    lab = LabServer(lambda: lab_site(scenario))
    lab.start()
    def vanish():  # the lab vanishes mid-test, after 200 steps (the paced run takes 0.9 s)
        deadline = time.monotonic() + 60
        while lab.stats().get("steps", 0) < 200 and time.monotonic() < deadline:
            time.sleep(0.005)
        lab.stop()

    threading.Thread(target=vanish, daemon=True).start()
    with pytest.raises(VbcsError) as e:
        hybrid(CASE1, sets, "handcoded", tmp_path, site_url=lab.url, reference=False, realtime=True)
    assert "lab link lost at t = " in str(e.value)
    import json

    s = json.loads((tmp_path / "summary.json").read_text())
    # held at most max_hold = 3 steps in a row before the stop (an earlier held step of a loaded machine may add to "held")
    assert s["reason"].startswith("lab link lost") and s["hybrid"]["link"]["max_consecutive_held"] == 3
