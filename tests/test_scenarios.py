"""Scenarios: loading, overrides, every shipped scenario runs, bad input gives one clear line."""

import json
import subprocess
import sys

import pytest
from conftest import ROOT

from vbcs_mb.errors import ScenarioError
from vbcs_mb.output import read_timeseries
from vbcs_mb.scenario.loader import load, load_text

SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))


def vbcs(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "vbcs_mb.cli", *map(str, args)], cwd=cwd, capture_output=True,
                          text=True, timeout=300)


def test_required_scenarios_exist():
    assert {"case1.toml", "case2.toml", "case2_160ms.toml"} <= {p.name for p in SCENARIOS}
    assert load(ROOT / "scenarios/case2_160ms.toml")["run.speed_kmh"] == pytest.approx(576.0)  # 160 m/s


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_shipped_scenario_runs(path, tmp_path):
    # coarse settings: fewer elements and a short duration keep the suite fast
    r = vbcs("run", path, "--set", "bridge.elements_per_span=10", "--set", "run.t_end=0.3", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    data = read_timeseries(tmp_path / "timeseries.csv")
    assert list(data)[0] == "t" and len(data["t"]) == s["steps"] + 1
    assert s["timing"]["real_time_factor"] > 0 and s["status"] == "complete" and s["reason"] is None


def test_run_outputs_contract(tmp_path):
    r = vbcs("run", ROOT / "scenarios/case1.toml", "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("status", "reason", "peaks", "dynamic_amplification", "daf", "max_deck_acceleration_30hz",
                "contact_force_min", "contact_force_max", "steps", "timing", "versions", "scenario_sha256"):
        assert key in s
    assert set(s["timing"]) == {"wall_time", "wall_time_total", "us_per_step", "real_time_factor", "runs"}
    data = read_timeseries(tmp_path / "timeseries.csv")
    assert set(data) == {"t", "span1.mid.disp", "span1.mid.vel", "span1.mid.acc", "car1.body.disp", "car1.x",
                         "contact1.disp", "contact1.force"}
    # Case 1 with the paper's roughness: the deck is pressed down (negative, y up), the static 2.206 mm exceeded
    # t_end = "auto": the crossing (25 m at 100 km/h = 0.9 s = 900 steps) plus the free-vibration tail,
    # one period of the first mode (1 / 4.778 Hz) and the 30 Hz filter's settle time (0.1 s): 309 steps
    assert data["span1.mid.disp"].min() < -2.3e-3 and s["steps"] == 900 + 309
    assert s["dynamic_amplification"]["span1"] == pytest.approx(-data["span1.mid.disp"].min() / 2.2062e-3, rel=1e-3)


def test_set_overrides_and_auto_dt():
    s = load(ROOT / "scenarios/case1.toml", ["run.speed_kmh=120", "run.dt=\"auto\"", "roughness.class=b"])
    assert s["run.speed_kmh"] == 120.0 and s["roughness.class"] == "B"
    setup = s.to_setup()
    # the verification's first step: paper Eq. (13) rounded down to 3 digits; with run.verify = "off" Eq. 13 itself
    assert setup.dt == 1.06e-3 and setup.dt_auto and setup.dt <= 1 / (10 * 120 / 3.6 * 2.83)
    off = load(ROOT / "scenarios/case1.toml", ["run.speed_kmh=120", "run.dt=\"auto\"", "run.verify=\"off\""])
    assert off.to_setup().dt == pytest.approx(1 / (10 * 120 / 3.6 * 2.83))
    # the crossing plus the free-vibration tail (1 / f1 + 3 / 30 Hz)
    assert setup.t_end == pytest.approx(25.0 / (120 / 3.6) + 1 / 4.7779 + 0.1, rel=1e-4)


def test_identical_runs_are_bit_identical(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        assert vbcs("run", ROOT / "scenarios/case1.toml", "--out", d).returncode == 0
    assert (a / "timeseries.csv").read_bytes() == (b / "timeseries.csv").read_bytes()


BAD = [
    ('[run]\nspeed_kmh = = 3\n', [], "bad.toml: TOML syntax error: Invalid value (at line 2, column 13)"),
    ('[run]\nsped_kmh = 100\n', [], "bad.toml: run.sped_kmh: unknown key, did you mean 'speed_kmh'?"),
    ('[brige]\nspans = 1\n', [], "bad.toml: [brige]: unknown section, did you mean 'bridge'?"),
    ('[run]\nspeed_kmh = "fast"\n', [], "bad.toml: run.speed_kmh: expected a number in km/h, got 'fast'"),
    ('[bridge]\nspan_length = -25.0\n', [], "bad.toml: bridge.span_length: expected a positive number in m, got -25.0"),
    ('[run]\ndt = 0\n', [], "bad.toml: run.dt: expected a positive number in s, got 0.0"),
    ('[bridge]\nspans = 1.5\n', [], "bad.toml: bridge.spans: expected a whole number, got 1.5"),
    ('[roughness]\nfile = "nowhere.csv"\n', [], "bad.toml: roughness.file: file not found: {dir}/nowhere.csv"),
    ('[vehicle]\nmodel = "trian"\n', [], "bad.toml: vehicle.model: unknown model 'trian', did you mean 'train'?"),
    ("", ["run.speed_kmh"], "bad.toml: --set run.speed_kmh: expected section.key=value, e.g. run.speed_kmh=120"),
    ("", ["run.speed_kmh=0"], "bad.toml: run.speed_kmh: expected a positive number in km/h, got 0.0"),
]


@pytest.mark.parametrize("text, sets, message", BAD, ids=[m.split(": ")[1] for _, _, m in BAD])
def test_bad_input_one_line_exit_2(tmp_path, text, sets, message):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    args = ["run", f, "--out", tmp_path / "out"]
    for s in sets:
        args += ["--set", s]
    r = vbcs(*args)
    expected = message.replace("bad.toml", str(f)).replace("{dir}", str(tmp_path))
    assert r.returncode == 2
    assert r.stderr == f"vbcs: error: {expected}\n"
    assert "Traceback" not in r.stdout + r.stderr


def test_missing_scenario_file(tmp_path):
    r = vbcs("run", tmp_path / "missing.toml")
    assert r.returncode == 2 and r.stderr == f"vbcs: error: {tmp_path / 'missing.toml'}: file not found\n"


def test_loader_errors_are_scenario_errors():
    with pytest.raises(ScenarioError):
        load_text("[run]\nintegrator = \"euler\"\n", "x.toml")
