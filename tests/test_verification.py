"""Solution verification (vbcs_mb.verification, vbcs_mb.verified): every run measures its own error by
step halving, reports the finest run with that error, refines until run.tolerance holds or refuses in
one line with the step that holds; the causes the input-space draws found are fixed (a profile
coarser than a step's travel, a step-dependent modal cut-off); Exudyn's guard on the physical scale."""

import json
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

import vbcs_mb.api as vb
import vbcs_mb.verification as vf
from vbcs_mb import verified
from vbcs_mb.engines import make_engine
from vbcs_mb.run import simulate

CASE1 = ROOT / "scenarios/case1.toml"
SHORT = {"bridge": {"elements_per_span": 20}, "run": {"t_end": 0.5}}
EL = {"elements_per_span": 20}


def test_observed_order_and_estimate_of_a_second_order_sequence():
    # three runs with an error c h^2 exactly: order 2 observed, estimate 1.25 x the true error (the GCI's factor);
    # two runs: the estimate is the difference itself (factor 3 on d / 3)
    t = np.linspace(0, 1, 201)
    x = np.sin(2 * np.pi * t)
    runs = [x + 1e-3 * h * h * np.cos(5 * t) for h in (4.0, 2.0, 1.0)]
    E, p = vf.estimate(runs)
    true = 100 * np.linalg.norm(runs[-1] - x) / np.linalg.norm(runs[-1])
    assert p == pytest.approx(2.0, abs=1e-9) and E == pytest.approx(1.25 * true, rel=1e-9)
    E2, p2 = vf.estimate(runs[1:])
    assert p2 is None and E2 == pytest.approx(100 * np.linalg.norm(runs[2] - runs[1]) / np.linalg.norm(runs[2]))


def test_a_slow_or_diverging_sequence_is_estimated_at_the_lowest_order():
    # d stays the same (order 0): p is clipped to 0.5 and E = 1.25 d / (sqrt 2 - 1) = 3.02 d, never below d
    E, p = vf.from_differences([1.0, 1.0])
    assert p == 0.0 and E == pytest.approx(1.25 / (2**0.5 - 1))
    assert vf.from_differences([1.0, 0.01])[1] > 2 and vf.from_differences([1.0, 0.01])[0] == pytest.approx(1.25 * 0.01 / 3)



def test_an_oscillating_sequence_observes_no_order_and_is_not_extrapolated():
    # Exudyn's undamped moving force at 20 km/h: the acceleration peak at 0.25, 0.125, 0.0625 ms; the sizes of the
    # differences alone read as order 2.03 (E 0.49 %) while the run at 15.6 us is 1.99 % away from the last
    peaks = [np.array([0.08129721566838621]), np.array([0.08533566923939245]), np.array([0.08434618274850321])]
    assert vf.oscillates(peaks)
    E, p = vf.estimate(peaks)
    d = [100 * abs(float(peaks[i + 1][0] - peaks[i][0])) / float(peaks[2][0]) for i in range(2)]
    assert p is None and E == pytest.approx(1.25 * max(d)) and E > 1.99
    assert vf.from_differences(d)[1] == pytest.approx(2.03, abs=0.01)  # what the sizes alone would claim
    # histories: differences that point the same way are not oscillating, opposite ways are
    t = np.linspace(0, 1, 201)
    x = np.sin(2 * np.pi * t)
    assert not vf.oscillates([x + 1e-3 * h * h * np.cos(5 * t) for h in (4.0, 2.0, 1.0)])
    assert vf.oscillates([x + 1e-3 * (-2.0) ** k * np.cos(5 * t) for k in (2, 1, 0)])
    # the cautious advice where the runs oscillate: the lowest order, not the formal one
    assert vf.step_for(1.0, 4.0, None, 0.5, oscillating=True) == pytest.approx((0.4 / 4.0) ** 2)


def test_an_error_the_formal_order_cannot_bring_within_the_budget_is_refused_at_once():
    # 6 % at h / 4 with a tolerance of 0.5 %: even order 2 needs h / 4 x (0.4 / 6)^(1/2) = h / 15.5, within h / 64;
    # 100 % needs h / 63: within; 200 %: h / 89: beyond
    assert not verified._hopeless(6.0, 0.25, 1.0, 0.5)
    assert not verified._hopeless(100.0, 0.25, 1.0, 0.5)
    assert verified._hopeless(200.0, 0.25, 1.0, 0.5)
    assert not verified._hopeless(None, 0.25, 1.0, 0.5)  # not finite: refined (or refused by the budget)

def test_case1_reports_the_finest_run_with_its_error_and_the_error_is_right():
    sc = vb.load(CASE1, **SHORT)
    r = vb.run(sc)
    v = r.verification
    # 1, 0.5 ms: the two runs' estimate (0.21 %, the 30 Hz deck acceleration, the largest judged channel) is within
    # a quarter of 2 %: accepted without a third run; the unfiltered peak, advisory, is estimated at 1.5 %
    assert v["status"] == "verified" and v["mode"] == "on" and v["steps"] == [1e-3, 5e-4]
    assert v["dt_reported"] == 5e-4 and v["channels"]["span1.mid.disp"]["order"] is None  # two runs: no order
    assert r.summary["dt"] == 1e-3 and len(r.t) == 501  # the output grid is the step asked for
    g = v["governing"]
    assert g["error"] <= verified.TWO_RUNS * v["tolerance"] and g["channel"] == "span1.mid.acc_30hz"
    assert set(v["channels"]) >= {"span1.mid.disp", "span1.mid.acc.peak", "span1.mid.acc_30hz", "car1.body.disp",
                                  "car1.body.acc_30hz", "contact1.force.peak", "contact1.force_30hz"}
    assert [k for k, c in v["channels"].items() if c.get("advisory")] == ["span1.mid.acc.peak"]
    # the truth: the same model at a sixteenth of the reported step; every channel within its estimate (measured:
    # 30 Hz deck acceleration 0.070 % true, 0.21 % estimated; the peak 0.39 % true, 1.5 % estimated)
    setup = sc.to_setup()
    h = v["dt_reported"] / 16
    fine = simulate(make_engine("handcoded", replace(setup, dt=h)), None, analyse=False)
    A = vf.reported(setup, r, 1e-3)
    B = vf.compared_run(setup, fine.channels, h, round(1e-3 / h), 500)
    for name, d in v["channels"].items():
        true = vf._rel(A[name] - B[name], float(np.linalg.norm(B[name])))
        assert true <= d["error"] * 1.01 + 1e-9, (name, true, d)


def test_a_run_beyond_its_tolerance_is_refined_with_a_notice_or_refused_in_one_line(tmp_path):
    # a judged channel beyond the tolerance: from 6 ms (central differences, 2 %), the 30 Hz deck acceleration is
    # estimated 4.95 % off at 1.5 ms from the runs at 6, 3, 1.5 ms (observed order below 0.5: not yet asymptotic);
    # "on" halves once (0.25 % at 0.75 ms), "refuse" refuses naming it, with the cautious step of order 0.5
    sc = vb.load(CASE1, bridge=EL, run={"t_end": 0.5, "dt": 0.006})
    r = vb.run(sc)
    v = r.verification
    assert v["status"] == "verified" and v["steps"] == [6e-3, 3e-3, 1.5e-3, 7.5e-4] and v["governing"]["error"] <= 2
    assert [w.split(" is ")[0] for w in r.warnings if "repeating at dt" in w] == ["verification: span1.mid.acc_30hz"]
    args = [sys.executable, "-m", "vbcs_mb.cli", "run", str(CASE1), "--out", str(tmp_path / "o"), "--set",
            'run.verify="refuse"', "--set", "run.t_end=0.5", "--set", "bridge.elements_per_span=20", "--set",
            "run.dt=0.006"]
    p = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert "run.dt: the estimated error of span1.mid.acc_30hz is " in p.stderr and "use run.dt <= " in p.stderr
    assert not (tmp_path / "o").exists()  # a refused run leaves no result behind
    advised = float(p.stderr.rsplit("use run.dt <= ", 1)[1].split(" s")[0])
    # following the advice: accepted (refuse mode), and right against the finer run
    ok = vb.run(vb.load(CASE1, bridge=EL, run={"t_end": 0.5, "dt": advised, "verify": "refuse"}))
    assert ok.verification["status"] == "verified" and ok.verification["governing"]["error"] <= 2


def test_dt_auto_finds_the_coarsest_step_that_meets_the_tolerance():
    r = vb.run(vb.load(CASE1, bridge=EL, run={"dt": "auto", "t_end": 0.5}))
    v = r.verification
    assert v["verified_dt"] == r.summary["dt"] and np.allclose(np.diff(r.t), v["verified_dt"]) and r.t[-1] >= 0.5
    for lv in v["levels"]:  # every step tried: within the tolerance exactly when not coarser than verified_dt
        assert (lv["error"] <= v["tolerance"]) == (lv["dt"] <= v["verified_dt"])
    assert len(v["steps"]) <= 2 + verified.MAX_DOUBLINGS + verified.MAX_HALVINGS


def test_summary_json_holds_the_verification_block(tmp_path):
    r = vb.run(vb.load(CASE1, **SHORT), out=tmp_path / "o")
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    v = s["verification"]
    assert set(v) >= {"mode", "status", "tolerance", "norm", "steps", "dt_reported", "verified_dt", "governing",
                      "channels", "levels", "runs"}
    assert v == json.loads(json.dumps(r.verification))
    assert [x["dt"] for x in s["timing"]["runs"]] == v["steps"]
    off = vb.run(vb.load(CASE1, bridge=EL, run={"verify": "off"}))
    assert off.verification["status"] == "skipped" and off.summary["timing"].get("runs") is None


def test_a_coarse_start_the_pre_check_refuses_starts_finer_with_a_notice():
    # 10 ms with central differences: unstable for the kept modes; "on" starts at a stable dt / 2^k
    r = vb.run(vb.load(CASE1, bridge=EL, run={"dt": 0.01, "t_end": 0.5}))
    assert r.summary["dt"] == 0.01 and r.verification["steps"][0] < 0.01
    assert any("starting at dt" in w for w in r.warnings)
    with pytest.raises(vb_errors().ScenarioError, match=r"run\.dt: central difference is unstable"):
        vb.run(vb.load(CASE1, bridge=EL, run={"dt": 0.01, "verify": "refuse"}))


def vb_errors():
    import vbcs_mb.errors as e

    return e


def test_the_issue_example_is_right_now():
    # 4 spans of 33.2 m, 389 km/h, sprung mass zeta_v 0.27 on a class C profile tabulated every 50 mm,
    # Newmark at 0.969 ms: 14.9 % off and accepted before (the damper sampled the table's slope jumps);
    # with the profile averaged over each step's travel the midspan is right at the asked step itself
    sys.path.insert(0, str(ROOT / "tests"))
    import input_space as space

    # (the tied wheel, as found: under the unilateral default this sprung mass lifts off, and Chen-Ricles, first
    # order through touchdowns, is 9 % off the event-located reference at this step, which verification refines)
    d = space.Draw(4, False, 0.0022, 30, "sdof", 1, 389.0, 0.000969, "file", 3, zeta_v=0.27, spacing=0.05,
                   tolerance=2.0, law="linear")
    folder = Path(tempfile.mkdtemp())
    sc = space.load(d, folder, "cr")
    setup = replace(sc.to_setup(), t_end=0.6)
    res = simulate(make_engine("handcoded", replace(setup, verify="level")), None)
    ref = space.reference(setup, res.t)
    assert 100 * space.midspan_rmsd(res, ref, 4) < 2.0


def test_the_auto_cut_off_does_not_depend_on_the_step_and_keeps_the_third_mode():
    # f1 = 12-20 Hz (short spans): 1 / (4 dt) dropped the third mode at dt 1.6-3.7 ms; now it is kept at any dt
    from vbcs_mb.engines.modes import needed_hz

    sc = vb.load(CASE1, bridge={"span_length": 14.0}, run={"dt": 3.5e-3})
    s = sc.to_setup()
    f3 = s.bridge.frequency(3)
    assert needed_hz(s) >= f3 and needed_hz(replace(s, dt=1e-4)) == needed_hz(s)


def test_guard_stops_a_midspan_300_times_its_static_deflection():
    from vbcs_mb.analysis import static_midspan_deflection
    from vbcs_mb.guard import Guard
    from vbcs_mb.guard import static_scale

    s = vb.load(CASE1).to_setup()
    g = Guard(["span1.mid.disp"], s.bridge, 0.0, static_scale(s))
    d = static_midspan_deflection(s)
    assert g.first_violation(np.array([[299 * d]])) is None
    assert g.first_violation(np.array([[-301 * d]])) is not None


def test_averaged_profile_keeps_a_steps_impulse():
    # the damper's impulse over a step, c int V r' dt, is c (r(x1) - r(x0)): the averaged slope at the step's
    # centre times its travel gives exactly that on a table whose slope jumps inside the step
    from vbcs_mb.roughness import TabulatedProfile
    from vbcs_mb.travel import averaged

    x = np.arange(0.0, 2.0, 0.05)
    p = TabulatedProfile(x, np.random.default_rng(1).normal(0, 1e-3, x.size))
    a = 0.13
    q = averaged(p, a)
    c = np.linspace(0.3, 1.5, 50)
    np.testing.assert_allclose(q.slope(c) * a, p(c + a / 2) - p(c - a / 2), rtol=1e-12, atol=1e-18)
    # and r_a is the mean of r over the window (a fine midpoint rule)
    u = (np.arange(4000) + 0.5) / 4000 - 0.5
    np.testing.assert_allclose(q(c), np.mean([p(c + a * ui) for ui in u], axis=0), atol=1e-9)


def test_exudyn_is_verified_and_its_files_are_bit_identical(tmp_path):
    # the same scenario and seed twice, in this process and in another: the same timeseries.csv, byte for byte,
    # and the same summary but for its timing
    sc = vb.load(CASE1, bridge={"elements_per_span": 10}, run={"t_end": 0.25}, roughness={"class": "C", "seed": 4})
    a = vb.run(sc, "exudyn", out=tmp_path / "a")
    vb.run(sc, "exudyn", out=tmp_path / "b")
    cmd = [sys.executable, "-m", "vbcs_mb.cli", "run", str(CASE1), "--engine", "exudyn", "--out", str(tmp_path / "c"),
           "--set", "bridge.elements_per_span=10", "--set", "run.t_end=0.25", "--set", 'roughness.class="C"', "--set",
           "roughness.seed=4"]
    assert subprocess.run(cmd, capture_output=True, timeout=600).returncode == 0
    v = a.verification
    assert v["status"] == "verified" and v["governing"]["error"] <= v["tolerance"]
    files = [(tmp_path / k / "timeseries.csv").read_bytes() for k in "abc"]
    assert files[0] == files[1] == files[2]
    sums = [json.loads((tmp_path / k / "summary.json").read_text()) for k in "abc"]
    for s in sums:
        s.pop("timing")
    assert sums[0] == sums[1] == sums[2]


@pytest.mark.parametrize("sets", [["run.speed_kmh=140", 'roughness.class="C"'],
                                  ["run.speed_kmh=393", "bridge.spans=5", 'roughness.class="D"'],
                                  ["run.speed_kmh=300", 'roughness.class="B"', "bridge.damping_ratio=0.0"]])
def test_the_pre_checks_advice_is_rounded_down_and_holds_for_every_rule(sets):
    # run.verify = "off": the a-priori rules alone; the step they advise passes all of them (the issue: rounded to
    # 3 digits upwards as often as down, and naming only the first rule that failed, so the next refused it)
    from vbcs_mb.errors import ScenarioError

    over = sets + ["run.tolerance=0.5", 'run.verify="off"', "run.dt=0.004", "bridge.elements_per_span=10",
                   'handcoded.integrator="cr"']
    with pytest.raises(ScenarioError, match="run.dt: ") as e:
        make_engine("handcoded", vb.load(CASE1, over).to_setup())
    advised = float(str(e.value).split("use dt <= ")[1].split(" s")[0])
    assert f"{advised:.3g}" == f"{advised:g}"  # three digits at most
    make_engine("handcoded", vb.load(CASE1, over[:-2] + [f"run.dt={advised}", 'handcoded.integrator="cr"',
                                                          "bridge.elements_per_span=10"]).to_setup()).close()


def test_the_raw_acceleration_peak_is_measured_and_warned_not_judged():
    # an undamped FE bridge's top modes ring: its unfiltered acceleration peak may not converge at any step a run
    # can afford (Case 1 in Exudyn: 8 % at 31 us); the judged channels govern, the peak gets a warning; a judged
    # channel above the tolerance governs whatever the peak's estimate; a peak that is not finite is judged
    block = {"dt_reported": 2.5e-4, "channels": {
        "span1.mid.disp": {"error": 0.3, "order": 2.0},
        "span1.mid.acc_30hz": {"error": 0.9, "order": 1.8},
        "span1.mid.acc.peak": {"error": 8.17, "order": None, "oscillating": True}}}
    assert vf.governing(block) == ("span1.mid.acc_30hz", 0.9)
    (line,) = vf.advisories(block, 2.0)
    assert line == ("verification: span1.mid.acc.peak (the unfiltered acceleration's peak) is estimated 8.17 % off "
                    "at dt = 0.00025 s (oscillating), above run.tolerance 2 %: advisory, not judged (the model's top "
                    "modes ringing); the EN 1990 deck acceleration span1.mid.acc_30hz is judged")
    block["channels"]["span1.mid.acc_30hz"]["error"] = 2.5
    assert vf.governing(block) == ("span1.mid.acc_30hz", 2.5)
    block["channels"]["span1.mid.acc.peak"]["error"] = 1.0
    assert vf.advisories(block, 2.0) == []
    block["channels"]["span1.mid.acc.peak"]["error"] = None
    assert vf.governing(block) == ("span1.mid.acc.peak", None) and vf.advisories(block, 2.0) == []


def test_exudyn_case1_is_accepted_with_its_raw_peak_advisory(tmp_path, capsys):
    # vbcs run of Case 1 in Exudyn (its 50 undamped elements, to 0.2 s: the entry and the first 7 m), verified: the
    # unfiltered peak is estimated 3.1 % off at 0.5 ms (judged, it was refined to 31 us and refused at 8 %); the
    # judged channels are within 0.15 % at two runs, so it is accepted, the peak stated and warned as advisory
    from vbcs_mb import cli

    rc = cli.main(["run", str(CASE1), "--engine", "exudyn", "--out", str(tmp_path / "r"), "--set", "run.t_end=0.2"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    (warning,) = err.splitlines()
    assert warning.startswith("vbcs: warning: verification: span1.mid.acc.peak (the unfiltered acceleration's peak) "
                              "is estimated ") and "advisory, not judged" in warning
    assert "verified: " in out and "; advisory, not judged: span1.mid.acc.peak " in out
    v = json.loads((tmp_path / "r/summary.json").read_text())["verification"]
    peak = v["channels"]["span1.mid.acc.peak"]
    assert v["status"] == "verified" and v["steps"] == [1e-3, 5e-4]
    assert peak["advisory"] is True and peak["error"] > v["tolerance"]
    judged = {k: c["error"] for k, c in v["channels"].items() if not c.get("advisory")}
    assert v["governing"] == {"channel": max(judged, key=judged.get), "error": max(judged.values()), "order": None}
    assert max(judged.values()) <= verified.TWO_RUNS * v["tolerance"]


def test_the_deck_acceleration_is_low_passed_before_it_is_sampled():
    # a finer run's top modes ring above the coarse grid's Nyquist frequency: 1005 Hz sampled every 1 ms reads as
    # 5 Hz, inside the 30 Hz band. The verification's 30 Hz channel and the summary's deck acceleration low-pass the
    # run on its own grid (8 kHz here) first: the 1005 Hz ringing, 3 x the 2 Hz signal, leaves them as they are
    from vbcs_mb.analysis import deck_acceleration_peak, lowpass_from_rest

    setup = vb.load(CASE1, run={"t_end": 1.0}).to_setup()
    h, stride, n = 1.25e-4, 8, 1000
    t = np.arange(8001) * h
    slow = np.sin(2 * np.pi * 2 * t)
    ring = 3 * np.sin(np.pi / 2 * np.minimum(t / 0.2, 1.0)) ** 2 * np.sin(2 * np.pi * 1005 * t)  # from rest
    rows = {"t": t, "span1.mid.disp": slow, "span1.mid.acc": slow + ring,
            "car1.body.disp": slow, "contact1.force": 5e4 + slow}
    got = vf.compared_run(setup, rows, h, stride, n)["span1.mid.acc_30hz"]
    clean = vf.compared_run(setup, {**rows, "span1.mid.acc": slow}, h, stride, n)["span1.mid.acc_30hz"]
    sampled = lowpass_from_rest(rows["span1.mid.acc"][::stride], 1e-3)  # sampled first: aliased to 5 Hz
    assert np.abs(got - clean).max() < 1e-4 and np.abs(sampled[:got.size] - clean).max() > 1.0
    assert abs(deck_acceleration_peak(rows["span1.mid.acc"], h, stride=stride)[0] - 1.0) < 1e-3
    assert deck_acceleration_peak(rows["span1.mid.acc"][::stride], 1e-3)[0] > 2.0


def test_the_stations_30hz_bands_are_low_passed_before_they_are_sampled():
    # as the deck's: a station's acceleration and reaction ring at 1005 Hz on a finer run's grid; the verification's
    # compared channels and the summary's station extremes low-pass them there first, then sample
    from vbcs_mb.analysis import station_fields

    setup = vb.load(CASE1, run={"t_end": 1.0}, output={"stations": ["span1@0.25", "support1"]}).to_setup()
    h, stride, n = 1.25e-4, 8, 1000
    t = np.arange(8001) * h
    slow = np.sin(2 * np.pi * 2 * t)
    ring = 3 * np.sin(np.pi / 2 * np.minimum(t / 0.2, 1.0)) ** 2 * np.sin(2 * np.pi * 1005 * t)
    clean = {"t": t, "span1.mid.disp": slow, "span1.mid.acc": slow, "car1.body.disp": slow,
             "contact1.force": 5e4 + slow, "span1@0.25.disp": slow, "span1@0.25.acc": slow,
             "support1.R": 1e5 * (1 + slow)}
    rows = {**clean, "span1@0.25.acc": slow + ring, "support1.R": 1e5 * (1 + slow + ring)}
    got, ref = (vf.compared_run(setup, r, h, stride, n) for r in (rows, clean))
    for name, scale in (("span1@0.25.acc_30hz", 1.0), ("support1.R_30hz", 1e5)):
        assert np.abs(got[name] - ref[name]).max() < 1e-4 * scale
    coarse = {k: v[::stride] for k, v in rows.items()}
    fine = station_fields(setup, coarse, (rows, h, stride))
    assert abs(fine["span1@0.25"]["acc_30hz_peak"] - 1.0) < 1e-3
    assert abs(fine["support1"]["R_30hz_max"] - 2e5) < 1e2 and abs(fine["support1"]["R_30hz_min"]) < 1e2
    sampled = station_fields(replace(setup, dt=h * stride), coarse)  # sampled first: the 1005 Hz reads as 5 Hz
    assert sampled["span1@0.25"]["acc_30hz_peak"] > 2.0 and sampled["support1"]["R_30hz_max"] > 3e5
