"""Inputs that once gave a wrong answer with exit 0, each with its behaviour now: a right answer
against the independent modal solution, or a one-line refusal with exit code 2.

The default integrator (central differences) used to diverge silently on damped bridges
(midspan 1e120 m, exit 0); the EN 1990 A2 deck acceleration was set by the filter's end
transient; a roughness file of +-1e308 ran to exit 0 with NaN in a non-JSON summary.
"""

import json

import numpy as np
import pytest
from conftest import ROOT
from input_space import midspan_rmsd as loaded_rmsd
from input_space import reference
from modal_reference import solve

from vbcs_mb import api, cli
from vbcs_mb.engines import make_engine
from vbcs_mb.analysis import deck_acceleration_peak, lowpass, settle_time

CASE1, CASE2 = ROOT / "scenarios/case1.toml", ROOT / "scenarios/case2.toml"


def midspan_rmsd(res, setup):
    """Largest RMSD over the loaded spans against the reference (modes to 1.25 x max(300 Hz, the roughness' top))."""
    return loaded_rmsd(res, reference(setup, res.t), setup.bridge.spans)


def test_damped_three_spans_at_250_kmh_is_right(tmp_path, capsys):
    # was: midspan 1e120 m, DAF 3e202, exit 0 (central differences with the damping at the predicted velocity)
    sets = ['roughness.class="none"', "bridge.spans=3", "bridge.damping_ratio=0.02", "run.speed_kmh=250"]
    rc = cli.main(["run", str(CASE1), "--out", str(tmp_path / "r"), *sum((["--set", s] for s in sets), [])])
    assert rc == 0, capsys.readouterr().err
    s = json.loads((tmp_path / "r/summary.json").read_text())
    assert s["status"] == "complete" and s["integrator"] == "central_difference"
    assert 1.0 < s["daf"] < 1.5  # a sprung mass at 250 km/h over 25 m spans (was 3e202)
    sc = api.load(CASE1, sets)
    res = api.run(sc)
    # the bound: 0.5 %
    assert midspan_rmsd(res, sc.to_setup()) < 5e-3


@pytest.mark.heavy
def test_paper_train_on_four_damped_spans_over_a_tabulated_profile_is_right(tmp_path):
    # was: NaN in every channel, exit 0. Three cars of the paper's train, 4 spans, 1 % damping, dt 0.5 ms,
    # over a tabulated profile (ISO class A, every 0.1 m), cut at 0.6 s (the first bogie on span 2) to bound the
    # reference's cost. On this profile's 0.1 m kinks at 160 km/h most of the 48 wheels lift off now and then
    # (the tied solution pulls up to -16 kN on a 30 kN wheel): the default unilateral run must be complete and
    # finite; its accuracy against the reference with flights is test_contact's. The accuracy check here is the
    # tied law's, against the tied modal reference: the reference with flights restarts at every one of the
    # wheels' thousands of landings (over 10 min).
    from vbcs_mb.roughness import ISO_CLASSES, HarmonicProfile

    x = np.arange(-80.0, 200.0, 0.1)
    np.savetxt(tmp_path / "profile.csv", np.column_stack([x, HarmonicProfile.generate(ISO_CLASSES["A"], 4)(x)]),
               delimiter=",", header="x,r", comments="", fmt="%.9g")
    sets = ["vehicle.cars=3", "bridge.spans=4", "bridge.damping_ratio=0.01", "run.dt=0.0005",
            f'roughness.file="{tmp_path / "profile.csv"}"', "run.t_end=0.6"]
    res = api.run(api.load(CASE2, sets), out=tmp_path / "r")
    assert res.status == "complete" and all(np.isfinite(v).all() for v in res.channels.values())
    assert json.loads((tmp_path / "r/summary.json").read_text())["status"] == "complete"
    sc = api.load(CASE2, [*sets, 'contact.law="linear"'])
    res = api.run(sc)
    assert res.status == "complete" and midspan_rmsd(res, sc.to_setup()) < 5e-3


@pytest.mark.parametrize("damping", [0.017, 0.05])
def test_single_span_damped_at_1_ms_is_right(damping):
    # was: divergence from a damping ratio of about 0.017 at dt = 1 ms (the 234 Hz mode grew x1.31 a step)
    sc = api.load(CASE1, [f"bridge.damping_ratio={damping}"])
    res = api.run(sc)
    assert res.status == "complete"
    eng = make_engine("handcoded", sc.to_setup())
    # the scheme's own limit w dt < 2 at the highest kept mode (the 3rd, 43.0 Hz: the "auto" cut-off keeps the
    # modes carrying more than 0.2 % of the static midspan deflection, the 5th carries 0.16 %); the wheel's
    # contact spring stiffens it by 0.2 %
    assert eng.describe()["critical_dt"] == pytest.approx(2 / (2 * np.pi * sc.bridge().frequency(3)), rel=5e-3)
    assert midspan_rmsd(res, sc.to_setup()) < 5e-3


def test_deck_acceleration_of_a_damped_bridge_matches_the_modal_solution(tmp_path):
    # EN 1990 A2 on a damped span (2 %), one moving force at 160 km/h: the engine's filtered peak against the
    # independent modal solution (12 modes, Rayleigh damping per mode) on a record long on both sides (at rest
    # before t = 0, 2 s of free vibration after), sampled 10x finer and low-passed the same way. Bound 2 %, as
    # for Fryba's undamped series (tests/test_analysis.py).
    from vbcs_mb.scenario.loader import load_text

    sc = load_text('[vehicle]\nmodel = "moving_force"\n[bridge]\ndamping_ratio = 0.02\n[run]\nspeed_kmh = 160.0\n',
                   tmp_path / "mf.toml")
    setup = sc.to_setup()
    res = api.run(sc)
    dt = setup.dt
    peak, k = deck_acceleration_peak(res["span1.mid.acc"], dt)
    fine = 10
    t = np.arange(0, (len(res.t) + int(round(2.0 / dt))) * fine) * (dt / fine)
    ref = solve(setup.vehicle, setup.bridge, setup.speed, setup.profile, t, modes=12)["span1.mid.acc"]
    n0 = int(round(1.0 / dt)) * fine
    ref = lowpass(np.concatenate([np.zeros(n0), ref]), dt / fine)[n0::fine]
    expected = np.max(np.abs(ref[: len(res.t) - int(np.ceil(settle_time() / dt))]))
    assert peak == pytest.approx(expected, rel=0.02)
    assert res.summary["max_deck_acceleration_30hz"] == pytest.approx(peak, rel=1e-12)


def test_roughness_of_1e308_is_refused_in_one_line(tmp_path, capsys):
    # was: exit 0, "midspan peak nan mm, DAF nan", a summary.json with a bare NaN
    x = np.arange(-50.0, 200.0, 0.5)
    (tmp_path / "huge.csv").write_text("x,r\n" + "".join(f"{a:g},{1e308 if i % 2 == 0 else -1e308:g}\n"
                                                         for i, a in enumerate(x)))
    rc = cli.main(["run", str(CASE1), "--out", str(tmp_path / "r"), "--set", f'roughness.file="{tmp_path}/huge.csv"'])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err == (f"vbcs: error: {tmp_path}/huge.csv: roughness.file: line 2: r = 1e+308 m; expected a roughness, "
                   "|r| <= 1 m (a profile relative to the track's line)\n")
    assert not (tmp_path / "r").exists()  # refused before the first step: no result folder


@pytest.mark.parametrize("engine", ["handcoded", "exudyn"])
def test_a_start_that_is_not_physical_is_diverged_at_t_0(tmp_path, engine):
    # the same profile past the loader (a script's own Profile): the run loop stops before the first step,
    # status diverged, strict JSON, no rows kept (the CLI turns the DivergedError into one line and exit 2); the
    # Exudyn engine refuses it while building
    from dataclasses import replace

    from vbcs_mb.engines import make_engine
    from vbcs_mb.errors import VbcsError
    from vbcs_mb.roughness import TabulatedProfile
    from vbcs_mb.run import simulate

    x = np.arange(-50.0, 200.0, 0.5)
    prof = TabulatedProfile(x, np.where(np.arange(x.size) % 2 == 0, 1e308, -1e308))
    setup = replace(api.load(CASE1).to_setup(), profile=prof)
    with pytest.raises(VbcsError) as e:
        simulate(make_engine(engine, setup), tmp_path)
    assert "\n" not in str(e.value)
    if engine == "exudyn":  # refused while building (its static start on the roughness)
        assert "the roughness under the wheels at t = 0 is not a track irregularity" in str(e.value)
    else:
        text = (tmp_path / "summary.json").read_text()
        s = json.loads(text, parse_constant=lambda c: pytest.fail(f"summary.json holds {c}"))  # strict JSON
        assert s["status"] == "diverged" and s["steps"] == 0 and "t = 0.0000 s" in s["reason"]
        assert e.value.result.channels["t"].size == 0


def test_a_step_too_coarse_for_the_roughness_is_refused_in_one_line(capsys):
    # Case 1 at 140 km/h over ISO class C (RMS 15.9 mm, s = 3.98): the measured envelope 0.15 s (dt / 1 ms)^2 % of
    # central differences with a sprung mass allows dt <= 1 ms sqrt(0.5 / (0.15 s)) = 0.915 ms (vbcs_mb/accuracy.py)
    # (run.tolerance = 0.5: the bound this case was refused at; the default, 2 %, lets this step run; run.verify = "off": the a-priori
    # rules alone, as before verification)
    rc = cli.main(["run", str(CASE1), "--set", "run.speed_kmh=140", "--set", 'roughness.class="C"', "--set",
                   "run.tolerance=0.5", "--set", 'run.verify="off"', "--out", "/nonexistent/never-written"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith(f"vbcs: error: {CASE1}: run.dt: 0.001 s is too coarse for a 0.5 % accurate run: the "
                          "roughness (RMS 15.9 mm, s = 3.98) with this vehicle (car1.body: 3 Hz;")
    assert err.endswith("; use dt <= 0.000915 s (every rule holds there; or accept more: run.tolerance)\n")
    sc = api.load(CASE1, ["run.speed_kmh=140", 'roughness.class="C"', "run.dt=0.0009", "run.tolerance=0.5"])
    assert make_engine("handcoded", sc.to_setup()).describe()["accuracy_dt"] == pytest.approx(9.15e-4, rel=2e-3)
