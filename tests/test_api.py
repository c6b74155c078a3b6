"""The library API (vbcs_mb.api), the Result, strict summaries and result folders that never lie."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT

import vbcs_mb.api as vb
from vbcs_mb.errors import DivergedError, VbcsError
from vbcs_mb.output import ResultFolder, read_timeseries, strict, write_summary

CASE1 = ROOT / "scenarios/case1.toml"
COARSE = {"bridge": {"elements_per_span": 10}, "run": {"t_end": 0.3}}


def test_run_in_memory_gives_named_arrays_and_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    r = vb.run(vb.load(CASE1, **COARSE))
    assert r.path is None and not any(tmp_path.iterdir())
    assert r.status == "complete" and r.summary["steps"] == 300 and r.t[-1] == pytest.approx(0.3)
    assert r["span1.mid.disp"].shape == (301,) and r.names[0] == "span1.mid.disp"
    df = r.to_dataframe()
    assert list(df.columns) == r.names and df.index.name == "t" and df["car1.body.disp"].iloc[-1] == r["car1.body.disp"][-1]


def test_run_to_a_folder_equals_the_in_memory_result(tmp_path):
    sc = vb.load(CASE1, **COARSE)
    mem, disk = vb.run(sc), vb.run(sc, out=tmp_path / "out")
    assert disk.path == tmp_path / "out" and sorted(p.name for p in disk.path.iterdir()) == [
        ".vbcs-result", "summary.json", "timeseries.csv"]  # the marker: a folder vbcs wrote (vbcs_mb/resultfolder.py)
    d = read_timeseries(disk.path / "timeseries.csv")
    for ch in mem.channels:  # the CSV keeps 10 significant digits
        np.testing.assert_allclose(d[ch], mem[ch], rtol=1e-9, atol=1e-12 * (np.abs(mem[ch]).max() + 1e-300))
    s = json.loads((disk.path / "summary.json").read_text())
    assert {k: v for k, v in s.items() if k != "timing"} == {k: v for k, v in strict(mem.summary).items()
                                                             if k != "timing"}


def test_load_takes_sections_and_set_strings():
    sc = vb.load(CASE1, ["run.speed_kmh=140"], roughness={"class": "C"})
    assert sc["run.speed_kmh"] == 140.0 and sc["roughness.class"] == "C"
    with pytest.raises(VbcsError, match=r"run\.sped_kmh: unknown key, did you mean 'speed_kmh'\?"):
        vb.load(CASE1, run={"sped_kmh": 1})


def test_moved_engine_settings_say_where_they_went():
    with pytest.raises(VbcsError, match=r"run\.integrator: this key is now handcoded\.integrator"):
        vb.load(CASE1, run={"integrator": "newmark"})
    with pytest.raises(VbcsError, match=r"bridge\.modal_cutoff_hz: this key is now handcoded\.modal_cutoff_hz"):
        vb.load(CASE1, bridge={"modal_cutoff_hz": 0})


def test_strict_json_has_no_nan_and_says_why():
    s = strict({"daf": float("nan"), "peaks": {"a": np.float64(np.inf), "b": 1.0}, "n": np.int64(3)})
    assert s == {"daf": None, "peaks": {"a": None, "b": 1.0}, "n": 3,
                 "undefined": {"daf": "not a finite number (nan)", "peaks.a": "not a finite number (inf)"}}
    json.dumps(s, allow_nan=False)  # RFC 8259


def test_summary_json_is_strict_even_with_nan(tmp_path):
    write_summary(tmp_path / "summary.json", {"status": "complete", "x": [1.0, float("-inf")]})
    text = (tmp_path / "summary.json").read_text()
    assert "Infinity" not in text and json.loads(text)["undefined"] == {"x[1]": "not a finite number (-inf)"}


def test_an_absurd_roughness_file_is_refused_before_the_first_step(tmp_path):
    # r = +-1e308 once ran to exit 0 with NaN everywhere: it must be refused before the first step
    prof = tmp_path / "bad.csv"
    prof.write_text("x,r\n0,0\n1,1e308\n2,-1e308\n3,0\n")
    r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "run", str(CASE1), "--set", f'roughness.file="{prof}"',
                        "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and r.stderr == (f"vbcs: error: {prof}: roughness.file: line 3: r = 1e+308 m; expected a "
                                              "roughness, |r| <= 1 m (a profile relative to the track's line)\n")
    assert sorted(tmp_path.iterdir()) == [prof]  # no result folder, no scratch folder, no lock


def test_an_absurd_api_profile_is_refused_in_one_line_without_warnings(tmp_path):
    # the API's own profile object skips the TOML loader's |r| <= 1 m rule: the build's pre-checks stay silent
    # (numpy warnings raised as errors here) and the guard refuses at the first step
    import warnings
    from dataclasses import replace

    from vbcs_mb.engines import make_engine
    from vbcs_mb.roughness import TabulatedProfile
    from vbcs_mb.run import simulate

    setup = replace(vb.load(CASE1, run={"t_end": 0.2}).to_setup(),
                    profile=TabulatedProfile([0.0, 1.0, 2.0, 3.0], [0.0, 1e308, -1e308, 0.0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(DivergedError) as e:
            simulate(make_engine("handcoded", setup), tmp_path / "o")
    assert str(e.value) == ("the solution diverged at t = 0.0000 s: span1.mid.acc is not finite; likely cause: "
                            "the roughness profile is not finite (check roughness.file)")


def test_a_diverged_run_keeps_its_rows_and_says_so(tmp_path):
    # a roughness that turns NaN at x = 5 m (an API user's own profile): the guard stops the run at once
    from dataclasses import replace

    from engine_contract import NaNAfter

    from vbcs_mb.engines import make_engine
    from vbcs_mb.run import simulate

    setup = replace(vb.load(CASE1, run={"t_end": 0.5}).to_setup(), profile=NaNAfter(5.0))
    with pytest.raises(DivergedError) as e:
        simulate(make_engine("handcoded", setup), tmp_path)
    assert "\n" not in str(e.value) and str(e.value).startswith("the solution diverged at t = 0.1")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "diverged" and s["reason"] == str(e.value)
    d = read_timeseries(tmp_path / "timeseries.csv")
    assert len(d["t"]) == s["steps"] + 1 > 150 and all(np.isfinite(v).all() for v in d.values())
    assert e.value.result.summary["steps"] == s["steps"] and e.value.result.t[-1] == d["t"][-1]


def test_result_folder_is_replaced_only_when_complete(tmp_path):
    dest = tmp_path / "res"
    with ResultFolder(dest) as tmp:
        (tmp / "timeseries.csv").write_text("t\n0\n")
        write_summary(tmp / "summary.json", {"status": "complete", "run": 1})
    assert json.loads((dest / "summary.json").read_text())["run"] == 1
    with pytest.raises(RuntimeError):  # a crash before the summary: the earlier result stays whole
        with ResultFolder(dest) as tmp:
            (tmp / "timeseries.csv").write_text("t\n0\n0.001\n")
            raise RuntimeError("crash")
    assert json.loads((dest / "summary.json").read_text())["run"] == 1
    assert (dest / "timeseries.csv").read_text() == "t\n0\n"
    (crashed,) = tmp_path.glob("res.vbcs-partial-*")  # and the partial one is clearly partial, and kept
    assert (crashed / "timeseries.csv").exists() and not (crashed / "summary.json").exists()
    with ResultFolder(dest) as tmp:  # the next run starts clean
        assert [p.name for p in tmp.iterdir()] == [".vbcs-result"]
        write_summary(tmp / "summary.json", {"status": "complete", "run": 2})
    assert sorted(p.name for p in dest.iterdir()) == [".vbcs-result", "summary.json"]
    assert (crashed / "timeseries.csv").exists() and sorted(tmp_path.iterdir()) == [dest, crashed]


def test_out_that_is_a_file_is_refused_in_one_line(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for cmd in ("run", "hybrid", "crosscheck"):
        r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", cmd, str(CASE1), "--out", str(f)],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and r.stderr == f"vbcs: error: --out {f}: expected a folder, but it is an existing file\n"
        assert f.read_text() == "x"


def test_sigkill_during_a_rerun_leaves_the_earlier_result_whole(tmp_path):
    out = tmp_path / "out"
    args = [sys.executable, "-m", "vbcs_mb.cli", "run", str(CASE1), "--out", str(out)]
    assert subprocess.run(args, capture_output=True, timeout=300).returncode == 0
    before = (out / "summary.json").read_text(), (out / "timeseries.csv").read_text()
    slow = args + ["--set", "handcoded.modal_cutoff_hz=0", "--set", 'handcoded.integrator="newmark"',
                   "--set", "run.dt=0.0002"]
    p = subprocess.Popen(slow, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120

    def partial():
        found = list(tmp_path.glob("out.vbcs-partial-*/timeseries.csv"))
        return found[0] if found else tmp_path / "none"

    while not (partial().exists() and partial().stat().st_size > 1000) and time.time() < deadline:
        time.sleep(0.05)
    partial = partial()
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=30)
    assert ((out / "summary.json").read_text(), (out / "timeseries.csv").read_text()) == before
    assert json.loads(before[0])["status"] == "complete"
    assert partial.exists() and not (partial.parent / "summary.json").exists()


def test_hybrid_result_holds_its_reference(tmp_path, monkeypatch):
    from vbcs_mb.hybrid import prepare

    monkeypatch.setattr(prepare, "_IDENTIFIED", {})  # no plant of an earlier test in this process
    r = vb.hybrid(vb.load(CASE1, run={"t_end": 0.4}), compensation="inverse", out=tmp_path / "h")
    ref = r.parts["reference"]
    assert ref.path == tmp_path / "h" / "reference" and (ref.path / "summary.json").exists()
    assert r.summary["metrics"]["span1.mid.disp"]["rmsd"] < 0.01
    assert (tmp_path / "h" / "commands.csv").exists() and sorted(tmp_path.iterdir()) == [tmp_path / "h"]
    assert math.isfinite(r.summary["tracking"]["act1"]["J2"])
    # the folder names its parts relative to itself (it was written under a scratch name, then renamed)
    assert r.summary["reference"]["dir"] == "reference"
    assert r.summary["hybrid"]["plant"]["source"].startswith("identified before this test")
    assert (tmp_path / "h" / "identify" / "commands.csv").exists()
    # the same virtual lab again in this process: its plant is reused, and the folder says so
    again = vb.hybrid(vb.load(CASE1, run={"t_end": 0.4}), compensation="inverse", out=tmp_path / "h2")
    assert again.summary["hybrid"]["plant"]["source"].startswith("earlier in this process")
    assert (tmp_path / "h2" / "identify" / "plant.json").exists()
    assert not (tmp_path / "h2" / "identify" / "commands.csv").exists()


def test_a_sweep_of_a_loaded_scenario_runs_its_values_not_only_its_file(monkeypatch, tmp_path):
    # values set on a loaded scenario (load's keywords) go into every point; a swept key wins over them
    from vbcs_mb.scenario.loader import load
    from vbcs_mb.sweep import core

    plans = []
    monkeypatch.setattr(core, "run_sweep", lambda pl, **kw: plans.append(pl) or pl)
    case1 = ROOT / "scenarios" / "case1.toml"
    sc = vb.load(case1, run={"speed_kmh": 140}, roughness={"class": "C"})
    vb.sweep(sc, [("vehicle.mass", [5000.0, 6000.0])], out=tmp_path)
    vb.sweep(sc, [("run.speed_kmh", [90, 110])], out=tmp_path)
    by_mass, by_speed = plans
    for p, mc in zip(by_mass.points, (5000.0, 6000.0)):
        want = load(case1, values={"run.speed_kmh": 140, "roughness.class": "C", "vehicle.mass": mc})
        assert p.digest == want.digest()
    for p, v in zip(by_speed.points, (90, 110)):
        assert p.digest == load(case1, values={"run.speed_kmh": v, "roughness.class": "C"}).digest()
    assert vb.sweep(case1, [("run.speed_kmh", [90])], out=tmp_path).points[0].digest == \
        load(case1, values={"run.speed_kmh": 90}).digest()  # a path: its file as it is


def _synthetic(scale=1.0, shift=0.0):
    from vbcs_mb.result import Result

    t = np.linspace(0.0, 1.0, 1001)
    w = np.sin(2 * np.pi * 3 * t) * 1e-3
    return Result({"t": t + shift, "span1.mid.disp": scale * w, "span2.mid.disp": -scale * w,
                   "car1.body.acc": scale * np.cos(2 * np.pi * 3 * t)}, {"engine": "handcoded", "status": "complete"})


def test_result_compare_gives_the_papers_metrics_on_the_common_channels():
    ref, test = _synthetic(), _synthetic(1.1)
    m = test.compare(ref)
    assert list(m) == ["span1.mid.disp", "span2.mid.disp"]  # default: the midspan displacements
    for v in m.values():
        assert v["pve"] == pytest.approx(0.1) and v["rmsd"] == pytest.approx(0.1) and v["cc"] == pytest.approx(1.0)
    assert test.compare(ref, "car1.*")["car1.body.acc"]["rmsd"] == pytest.approx(0.1)
    # another time grid: compared on the reference's, samples outside it left out
    late = _synthetic(1.0, shift=0.1).compare(ref, "span1.mid.disp")["span1.mid.disp"]
    assert late["rmsd"] > 0.5
    with pytest.raises(VbcsError, match=r"^no channel matches deck\.\*; the result has span1.mid.disp"):
        test.compare(ref, "deck.*")


def test_result_plot_draws_each_channel_against_the_reference_with_its_metrics():
    test, ref = _synthetic(1.1), _synthetic()
    fig = test.plot(["span*.mid.disp", "car1.body.acc"], reference=ref)
    titles = [ax.get_title() for ax in fig.axes]
    assert len(titles) == 3 and titles[0].startswith("span1.mid.disp\nhandcoded: PVE 10.00 %, RMSD 10.00 %")
    assert fig.axes[0].get_ylabel() == "mm" and fig.axes[2].get_ylabel() == "m/s²"
    test.parts["reference"] = ref  # a hybrid test's own reference is the default
    assert [ax.get_title() for ax in test.plot().axes] == titles[:2]
    alone = ref.plot("car1.body.acc")
    assert len(alone.axes) == 1 and alone.axes[0].get_title() == "car1.body.acc"


def test_check_says_what_a_run_would_do_without_running_it(tmp_path, monkeypatch):
    from vbcs_mb import run as run_module

    monkeypatch.setattr(run_module, "simulate", lambda *a, **k: pytest.fail("check ran the scenario"))
    case1 = ROOT / "scenarios" / "case1.toml"
    c = vb.check(vb.load(case1, run={"dt": 5e-4}))
    assert (c["engine"], c["dt"], c["verify"], c["tolerance"]) == ("handcoded", 5e-4, "on", 2.0)
    assert abs(c["steps"] - c["t_end"] / 5e-4) <= 1 and c["channels"] >= 8 and c["memory_bytes"] > 0
    with pytest.raises(VbcsError, match=r"run\.dt: central difference is unstable at dt = 0\.01 s"):
        vb.check(vb.load(case1, run={"dt": 0.01}))


def test_a_scenario_built_in_code_runs_as_its_toml_file_does(tmp_path):
    from vbcs_mb.scenario.loader import load, to_toml

    sections = {"bridge": {"span_length": 20.0, "elements_per_span": 10},
                "vehicle": {"model": "sdof", "mass": 4000.0, "k": 1.2e6},
                "run": {"speed_kmh": 120.0, "verify": "off"}, "roughness": {"class": "none"}}
    sc = vb.scenario(sections)
    (tmp_path / "same.toml").write_text(to_toml(sc))
    from_file = load(tmp_path / "same.toml")
    assert from_file.digest() == sc.digest()  # to_toml reads back to the same scenario
    a, b = vb.run(sc), vb.run(from_file)
    assert np.array_equal(a["span1.mid.disp"], b["span1.mid.disp"]) and a.summary["daf"] > 1.0
    assert np.array_equal(vb.run(sections)["span1.mid.disp"], a["span1.mid.disp"])  # a plain dict too
    with pytest.raises(VbcsError, match=r"bridge\.span_lenght: unknown key, did you mean 'span_length'\?"):
        vb.scenario({"bridge": {"span_lenght": 20.0}})
    # a sweep of it: its points load the resolved copy written beside the results
    res = vb.sweep(sc, [("run.speed_kmh", [100.0, 120.0])], workers=0, out=tmp_path / "sweep")
    assert len(list((tmp_path / "sweep").glob("scenario-*.toml"))) == 1
    assert list(res.to_dataframe()["daf"])[1] == pytest.approx(a.summary["daf"], rel=1e-12)


def test_api_tables_writes_the_markdown_and_says_each_test_as_it_starts(tmp_path, monkeypatch):
    # the plumbing only (the tests themselves are test_hybrid's): every case x compensator, a line each
    from vbcs_mb import compose
    from vbcs_mb.hybrid.names import COMPENSATIONS
    from vbcs_mb.result import Result

    seen = []

    def fake(sc, engine, compensation=None, out=None, **kw):
        seen.append((sc.path.stem, compensation))
        m = {"pve": 0.01, "rmsd": 0.02, "cc": 0.999}
        return Result({"t": np.zeros(1)}, {"metrics": {c: m for c in ("span1.mid.disp", "span1.mid.acc", "car1.body.disp",
                                                                       "car1.body.acc", "act1.meas")}}), None

    monkeypatch.setattr(compose, "hybrid_scenario", fake)
    lines = []
    text = vb.tables(ROOT / "scenarios", tmp_path, log=lines.append)
    assert seen == [(c, k) for c in ("case1", "case2") for k in COMPENSATIONS]
    assert lines[0] == "tables: case1 with none compensation (1 of 4)" and len(lines) == 8
    assert (tmp_path / "tables.md").read_text() == text and "**Table 5 (case1)" in text
