"""Bad and huge input, one case per row end in one line naming the key (or the file),
exit code 2, no traceback and no result files; resources are estimated before anything big exists.

Most rows run ``vbcs`` in-process (``vbcs_mb.cli.main``, the same parser and error funnel);
the rows whose point is the process's exit code run it as a subprocess.
"""

import json
import re
import subprocess
import sys
import time

import pytest
from conftest import ROOT

from vbcs_mb import estimate
from vbcs_mb.cli import main
from vbcs_mb.errors import ResourceError
from vbcs_mb.estimate import Limits, check_resources
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"
AVAILABLE = r"[\d.]+ [kMGTP]?B available"  # the machine's free memory, whatever it is


def vbcs(capsys, *args):
    rc = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return rc, out, err


def refused(capsys, tmp_path, message, *args, scenario=CASE1):
    """Run `vbcs run SCENARIO ARGS --out DIR`; expect exit 2, exactly `message` (a regex where it
    contains AVAILABLE) as the one line on stderr, and no result files."""
    out = tmp_path / "out"
    t0 = time.perf_counter()
    rc, stdout, err = vbcs(capsys, "run", scenario, *args, "--out", out)
    assert rc == 2, err
    assert time.perf_counter() - t0 < 10  # refused at once: nothing big was built first
    text = f"vbcs: error: {message}\n"
    if AVAILABLE in message:
        assert re.fullmatch(re.escape(text).replace(re.escape(AVAILABLE), AVAILABLE), err), err
    else:
        assert err == text
    assert "Traceback" not in err and stdout == ""
    assert not out.exists()  # no partial file that could pass for a result


# --- huge numbers: refused by the estimate, before the engine or the roughness is built -------
HUGE = [
    (["run.speed_kmh=1e308"], "run.speed_kmh: expected a number of magnitude at most 1e+30, got 1e+308"),
    (["run.speed_kmh=1e20"], "run.speed_kmh: expected a speed at which the crossing (25 m of bridge + 0 m of vehicle) "
                             "takes at least one step of 0.001 s (at most 9e+04 km/h), got 1e+20"),
    (["run.speed_kmh=1e-300"], "run.speed_kmh: expected a number of magnitude at least 1e-30, got 1e-300"),
    (["run.speed_kmh=1e-20"], "run.speed_kmh: needs about 1.3e+27 B of memory (time series: 9e+24 steps of 0.001 s "
                              f"x 8 channels: 1.3e+27 B), {AVAILABLE}; expected a higher speed or a shorter "
                              "run.t_end"),
    (["bridge.elements_per_span=1e7"], "bridge.elements_per_span: needs about 28.8 PB of memory (bridge: 2e+07 FE "
                                       f"DOFs, dense eigenproblems of 2e+07: 22.4 PB), {AVAILABLE}; expected fewer "
                                       "elements per span"),
    (["bridge.spans=100000"], "bridge.spans: needs about 2.03 PB of memory (bridge: 1e+07 FE DOFs, dense M and K: "
                              f"1.62 PB), {AVAILABLE}; expected fewer spans"),
    (["run.t_end=1e12"], "run.t_end: needs about 311 PB of memory (roughness table: 1.39e+15 points over 2.78e+13 m: "
                         f"167 PB), {AVAILABLE}; expected a shorter run.t_end"),
    (["bridge.spans=99999999999999999999"], "bridge.spans: needs about 2e+45 B of memory (bridge: 1e+22 FE DOFs, "
                                            f"dense M and K: 1.6e+45 B), {AVAILABLE}; expected fewer spans"),
    (["run.t_end=1e6"], "run.t_end: needs about 311 GB of memory (roughness table: 1.39e+09 points over 2.78e+07 m: "
                        f"167 GB), {AVAILABLE}; expected a shorter run.t_end"),
    (["roughness.bands=1e9"], "roughness.bands: needs about 165 GB of memory (roughness: 1e+09 bands: 165 GB), "
                              f"{AVAILABLE}; expected fewer bands"),
    (["run.dt=1e-30"], "run.dt: needs about 1.7e+32 B of memory (time series: 1.21e+30 steps of 1e-30 s x 8 "
                       f"channels: 1.7e+32 B), {AVAILABLE}; expected a larger run.dt"),
    (["run.speed_kmh=1e-320"], "run.speed_kmh: expected a number of magnitude at least 1e-30, got 1e-320"),
    (["bridge.gap=1e-40"], "bridge.gap: expected 0 or a number of magnitude at least 1e-30, got 1e-40"),
    (["bridge.EI=1e308"], "bridge.EI: expected a number of magnitude at most 1e+30, got 1e+308"),
]


@pytest.mark.parametrize("sets, message", HUGE, ids=[s[0] for s, _ in HUGE])
def test_huge_input_is_refused_naming_its_key(capsys, tmp_path, sets, message):
    args = [a for s in sets for a in ("--set", s)]
    refused(capsys, tmp_path, f"{CASE1}: {message}", *args)


# --- bytes that are not a scenario ------------------------------------------------------------
BYTES = [
    (b"[run]\nspeed_kmh = 1\xff0\n", "expected UTF-8 text, got byte 0xff at offset 19"),
    ("[run]\nspeed_kmh = 100\n".encode("utf-16"), "expected UTF-8 text, got UTF-16 (it starts with a UTF-16 "
                                                   "byte-order mark)"),
    ("[run]\nspeed_kmh = 100 # \u00e9\n".encode("latin-1"), "expected UTF-8 text, got byte 0xe9 at offset 24"),
    (b"[run]\nspeed_kmh = 100\x00\n", "TOML syntax error: Expected newline or end of document after a statement "
                                      "(at line 2, column 16)"),
    (b"\x89PNG\r\n\x1a\n", "expected UTF-8 text, got byte 0x89 at offset 0"),
]


@pytest.mark.parametrize("data, message", BYTES, ids=["latin-byte", "utf-16", "latin-1", "nul", "png"])
def test_a_file_that_is_not_utf8_toml_is_named(capsys, tmp_path, data, message):
    f = tmp_path / "bad.toml"
    f.write_bytes(data)
    refused(capsys, tmp_path, f"{f}: {message}", scenario=f)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    f = tmp_path / "bom.toml"
    f.write_bytes(b"\xef\xbb\xbf[run]\nspeed_kmh = 120\n")
    assert load(f)["run.speed_kmh"] == 120.0


# --- moving forces that are not numbers ---------------------------------------------------------
FORCES = [
    ("loads = [nan]", "vehicle.loads: expected a list of finite numbers in N, got [nan]"),
    ("loads = [1e5, 1e5]\npositions = [0, -inf]", "vehicle.positions: expected a list of finite numbers in m, "
                                                   "got [0.0, -inf]"),
    ("loads = [1e5, 1e5]\npositions = [0, inf]", "vehicle.positions: expected a list of finite numbers in m, "
                                                  "got [0.0, inf]"),
    ("loads = [1e5]\npositions = [-1e300]", "vehicle.positions: expected a list of numbers in m, each a number of "
                                            "magnitude at most 1e+30, got [-1e+300]"),
]


@pytest.mark.parametrize("keys, message", FORCES, ids=["nan-load", "minus-inf", "inf", "huge"])
def test_moving_forces_must_be_finite(capsys, tmp_path, keys, message):
    f = tmp_path / "mf.toml"
    f.write_text(f'[vehicle]\nmodel = "moving_force"\n{keys}\n')
    refused(capsys, tmp_path, f"{f}: {message}", scenario=f)


# --- model scripts that misbehave ---------------------------------------------------------------
SCRIPTS = [
    ("PARAMETERS = {}\ndef build(p):\n    return 1 / 0\n",
     "build() raised ZeroDivisionError: division by zero"),
    ("PARAMETERS = {}\ndef build(p):\n    return None\n",
     "build() returned None, expected a Vehicle (return b.build() of a VehicleBuilder)"),
    ("PARAMETERS = {}\ndef build(p):\n    return 'a car'\n",
     "build() returned str 'a car', expected a Vehicle (return b.build() of a VehicleBuilder)"),
    ("PARAMETERS = [1, 2]\ndef build(p):\n    return None\n",
     "PARAMETERS must be a dict of name -> Param, got list [1, 2]"),
    ("PARAMETERS = {'mass': 5.0}\ndef build(p):\n    return None\n",
     "PARAMETERS['mass'] must be a Param(default, unit, doc, kind, rule), got float 5.0"),
    ("from vbcs_mb.params import Param\nPARAMETERS = {'mass': Param(-1.0, 'kg', 'm', 'float', 'positive')}\n"
     "def build(p):\n    return None\n",
     "PARAMETERS['mass']: its default fails its own rule: expected a positive number in kg, got -1.0"),
    ("from vbcs_mb.params import Param\nPARAMETERS = {'mass': Param(1.0, 'kg', 'm', 'weird')}\n"
     "def build(p):\n    return None\n",
     "PARAMETERS['mass']: unknown kind 'weird', expected one of float, int, bool, str, floats, float|auto, choice"),
    ("PARAMETERS = {}\nbuild = 42\n", "build must be a function build(p) -> Vehicle, got int 42"),
    ("import sys\nPARAMETERS = {}\ndef build(p):\n    sys.exit(0)\n", "build() called sys.exit(0)"),
    ("import sys\nsys.exit(0)\n", "called sys.exit(0) while loading"),
    ("raise ImportError('no module named scipy2')\n", None),
    ("PARAMETERS = {}\n", None),
    ("from vbcs_mb.vehicle.builder import VehicleBuilder\nPARAMETERS = {}\ndef build(p):\n"
     "    b = VehicleBuilder('v')\n    body = b.body('car1.body', 1, float('nan'))\n"
     "    b.spring_damper('s', body, b.contact('contact1', 1, 0.0), 1e6)\n    return b.build()\n",
     "build() failed: body 'car1.body': mass must be a finite number, got nan"),
]


LOADING = {"import-error": "failed to load: ImportError: no module named scipy2", "no-build": "defines no build"}


@pytest.mark.parametrize("source, message", SCRIPTS, ids=["raises", "none", "string", "params-list", "params-float",
                                                          "bad-default", "bad-kind", "build-42", "exit-in-build",
                                                          "exit-on-import", "import-error", "no-build", "nan-mass"])
def test_a_misbehaving_model_script_is_named_with_its_function(capsys, tmp_path, source, message, request):
    (tmp_path / "models").mkdir()
    script = tmp_path / "models" / "bad_car.py"
    script.write_text(source)
    f = tmp_path / "s.toml"
    f.write_text('[vehicle]\nmodel = "bad_car"\n')
    what = f"{script} {LOADING[request.node.callspec.id]}" if message is None else f"{script}: {message}"
    refused(capsys, tmp_path, f"{f}: vehicle.model: model script {what}", scenario=f)


def test_control_characters_in_a_message_are_escaped(capsys, tmp_path):
    # a script's exception text reaches the terminal: a line break is collapsed, an ESC (a terminal
    # colour code) is shown escaped, so the error stays one line and cannot repaint the screen
    (tmp_path / "models").mkdir()
    script = tmp_path / "models" / "loud.py"
    script.write_text("PARAMETERS = {}\ndef build(p):\n    raise ValueError('red\\x1b[31m\\n  next line')\n")
    f = tmp_path / "s.toml"
    f.write_text('[vehicle]\nmodel = "loud"\n')
    refused(capsys, tmp_path, f"{f}: vehicle.model: model script {script}: build() failed: red\\x1b[31m next line",
            scenario=f)


def test_a_train_too_long_to_build_is_refused_first(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the preset (./models/train.py of the repository would say "model script ...")
    f = tmp_path / "t.toml"
    f.write_text('[vehicle]\nmodel = "train"\ncars = 10000000\n')
    refused(capsys, tmp_path, f"{f}: vehicle.cars: expected at most 1000 carriages, got 10000000", scenario=f)


def test_a_vehicle_that_cannot_stand_is_named(capsys, tmp_path):
    # one bogie, one secondary spring: nothing holds the body's pitch
    f = tmp_path / "t.toml"
    f.write_text('[vehicle]\nmodel = "train"\ncars = 1\nbogie_positions = [0.0]\nsecondary_offsets = [1.0]\n')
    refused(capsys, tmp_path, f"{f}: vehicle.model: vehicle 'train' has no static equilibrium: some body is not held "
                              "up by springs", scenario=f)


def test_sys_exit_0_in_a_script_does_not_exit_0(tmp_path):
    # the process itself: exit 2 with the line, never a silent 0
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "quits.py").write_text("import sys\nPARAMETERS = {}\ndef build(p):\n    sys.exit(0)\n")
    (tmp_path / "s.toml").write_text('[vehicle]\nmodel = "quits"\n')
    r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "run", "s.toml", "--out", "out"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr == "vbcs: error: s.toml: vehicle.model: model script models/quits.py: build() called sys.exit(0)\n"
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", ["/etc/passwd", "../models/quarter_car", "models/quarter_car", ".hidden",
                                  "C:\\models\\car"])
def test_a_model_name_is_never_a_path(capsys, tmp_path, name):
    f = tmp_path / "s.toml"
    f.write_text(f"[vehicle]\nmodel = {json.dumps(name)}\n")
    refused(capsys, tmp_path, f"{f}: vehicle.model: expected the name of a script in models/ or of a preset, not a "
                              f"path, got {name!r}", scenario=f)


def test_vbcs_keys_lists_a_scripts_keys(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)  # ./models holds the shipped scripts
    rc, out, err = vbcs(capsys, "keys", "hslm")
    assert rc == 0 and err == ""
    assert out.splitlines()[1:5] == [
        f'`[vehicle: model = "hslm" ({ROOT / "models/hslm.py"})]`', "", "| key | default | unit | meaning |",
        "| --- | --- | --- | --- |"]
    assert out.splitlines()[5] == "| `train` | `'A1'` | - | EN 1991-2 HSLM-A train, A1 to A10 (Table E.1) |"
    rc, out, err = vbcs(capsys, "keys", "two_axle", "--scenario", ROOT / "scenarios/two_axle.toml")
    assert rc == 0 and "| `front_distance` | `3.0` | m | body centre of mass to the front axle (a) |" in out
    rc, out, err = vbcs(capsys, "keys", "sdof")
    assert rc == 0 and "| `k` | `1595000.0` | N/m | suspension stiffness k_s |" in out
    rc, out, err = vbcs(capsys, "keys", "trian")
    assert rc == 2 and err == "vbcs: error: vbcs keys: vehicle.model: unknown model 'trian', did you mean 'train'?\n"


# --- the estimate: soft limits, the override, the first line of a long run, its cost -------------
def test_above_2_gb_of_output_a_run_asks_for_allow_large():
    setup = load(CASE1, ["run.t_end=1e5"]).to_setup()
    with pytest.raises(ResourceError) as e:
        check_resources(setup, memory=1e12, disk=1e13)  # a machine where it fits
    assert str(e.value) == (f"{CASE1}: run.t_end: writes about 11.2 GB of timeseries.csv (1e+08 steps x 8 channels), "
                            "more than the 2 GB allowed without run.allow_large = true (or --allow-large); expected a "
                            "shorter run.t_end, or allow it")
    lines = []
    est = check_resources(setup, allow_large=True, memory=1e12, disk=1e13, log=lines.append)
    assert lines == [est.line()] and lines[0].startswith("estimate: 1e+08 steps x 8 channels; memory 31.1 GB")
    with pytest.raises(ResourceError, match=r"run.t_end: writes about 11.2 GB of timeseries.csv \(1e\+08 steps x 8 "
                                            r"channels\), 5 GB free in None; expected a shorter run.t_end"):
        check_resources(setup, allow_large=True, memory=1e12, disk=5e9)  # allowed, but the disk is too small


def test_allow_large_is_a_key_and_a_flag(capsys, tmp_path, monkeypatch):
    # with tight limits, a Case 1 run is "large": refused, then allowed by the key or the flag
    monkeypatch.setattr(estimate, "LIMITS", Limits(output=1e4, long_output=1e4))
    refused(capsys, tmp_path, f"{CASE1}: run.t_end: writes about 136 kB of timeseries.csv (1.21e+03 steps x 8 "
                              "channels), more than the 10 kB allowed without run.allow_large = true (or "
                              "--allow-large); expected a shorter run.t_end, or allow it")
    for allow in (["--allow-large"], ["--set", "run.allow_large=true"]):
        rc, out, err = vbcs(capsys, "run", CASE1, *allow, "--out", tmp_path / "ok")
        assert rc == 0, err
        assert out.splitlines()[0] == ("estimate: 1.21e+03 steps x 8 channels; memory 6.8 MB (roughness: 1.02e+03 "
                                       "bands); timeseries.csv 136 kB; set-up about 0.008 s")


def test_a_short_run_prints_no_estimate(capsys, tmp_path):
    rc, out, err = vbcs(capsys, "run", CASE1, "--set", "run.t_end=0.05", "--out", tmp_path)
    assert rc == 0 and out.startswith("handcoded: 50 steps")


def test_the_hybrid_test_is_checked_too(capsys, tmp_path):
    rc, out, err = vbcs(capsys, "hybrid", CASE1, "--set", "roughness.bands=1e9", "--out", tmp_path / "h")
    assert rc == 2 and re.fullmatch(r"vbcs: error: .*case1.toml: roughness.bands: needs about 165 GB of memory "
                                    r"\(roughness: 1e\+09 bands: 165 GB\), " + AVAILABLE +
                                    r"; expected fewer bands\n", err), err
    assert not (tmp_path / "h").exists()


def test_the_crosscheck_is_checked_for_each_engine(capsys, tmp_path):
    # each engine's run counted twice (runs=2): the hand-coded one is refused first, before anything runs
    rc, out, err = vbcs(capsys, "crosscheck", CASE1, "--set", "roughness.bands=1e9", "--out", tmp_path / "c")
    assert rc == 2 and re.fullmatch(r"vbcs: error: .*case1.toml: roughness.bands: needs about 165 GB of memory "
                                    r"\(roughness: 1e\+09 bands: 165 GB\), " + AVAILABLE +
                                    r"; expected fewer bands\n", err), err
    assert not any(tmp_path.iterdir())  # no result folder, no scratch folder, no lock


def test_allow_large_leaves_the_digest_alone():
    # it lets a run start; the run's result is the same, so is the scenario's hash
    base = load(CASE1).digest()
    assert load(CASE1, ["run.allow_large=true"]).digest() == base != load(CASE1, ["run.speed_kmh=120"]).digest()


def test_the_estimate_is_cheap():
    # a few hundred float operations: microseconds, whatever the numbers (measured 100-400 us)
    setups = [load(CASE1, s).to_setup() for s in ([], ["bridge.spans=99999999999999999999"], ["run.t_end=1e12"])]
    setups.append(load(ROOT / "scenarios/case2.toml").to_setup())
    for s in setups:
        for engine in ("handcoded", "exudyn"):
            t0 = time.perf_counter()
            for _ in range(20):
                estimate.estimate(s, engine)
            assert (time.perf_counter() - t0) / 20 < 5e-3


def test_the_estimate_bounds_what_the_engines_take(tmp_path):
    # measured on the development machine: one span of 1000 elements, hand-coded with modes 268 MB,
    # without 290 MB; Exudyn 4000 elements 2.08 GB; 4e6 roughness bands 577 MB. The estimate must be
    # above each (it refuses by it) and within 2x (it must not refuse what fits).
    measured = [(["bridge.elements_per_span=1000"], "handcoded", 268e6),
                (["bridge.elements_per_span=1000", "handcoded.modal_cutoff_hz=0", 'handcoded.integrator="cr"'], "handcoded",
                 290e6),
                (["bridge.elements_per_span=4000", "run.t_end=0.01"], "exudyn", 2.08e9),
                (["roughness.bands=4000000"], "exudyn", 577e6)]
    for sets, engine, peak in measured:
        est = estimate.estimate(load(CASE1, sets).to_setup(), engine)
        assert peak < est.memory < 2 * peak, (sets, est.memory)


# --- steps the engine cannot take -----------------------------------------------------------------
def test_an_unstable_step_names_run_dt(capsys, tmp_path):
    # the full FE model (no modal truncation) under central differences at 1 ms
    refused(capsys, tmp_path, f"{CASE1}: run.dt: central difference is unstable at dt = 0.001 s: the highest mode "
                              "(60754 Hz, damping ratio 0) needs dt <= 5.23e-06 s; use handcoded.integrator = \"cr\" or "
                              "\"newmark\", or handcoded.modal_cutoff_hz = \"auto\"", "--set", "handcoded.modal_cutoff_hz=0")


def test_stiff_wheels_on_a_light_bridge_are_refused_before_they_diverge(capsys, tmp_path):
    # a 1e9 N/m suspension on a 10 kg/m bridge (f1 = 72 Hz): the "auto" cut-off keeps every FE mode (its contact
    # rule: so stiff a spring on the bridge's point flexibility); the contact spring stiffens them, the bound in
    # the stability check says 75 kHz for the highest coupled mode the step must hold (with the static rule's
    # three modes it said 952 Hz). Without the contacts' term the run would start, and diverge
    refused(capsys, tmp_path, f"{CASE1}: run.dt: central difference is unstable at dt = 0.001 s: the highest mode "
                              "(75028 Hz, damping ratio 0) needs dt <= 4.24e-06 s; use handcoded.integrator = \"cr\" or "
                              "\"newmark\", or run.dt <= 4.24e-06 s (the wheel contacts stiffen the kept modes)", "--set",
            "vehicle.k=1e9", "--set", "bridge.mass_per_length=10",
            "--set", 'run.verify="refuse"')  # "on" would start at a step that holds


def test_a_diverging_run_stops_with_one_line(capsys, tmp_path):
    # the same with Chen-Ricles: its explicit contact forces blow up; the divergence guard (vbcs_mb.guard)
    # stops the run at the first midspan beyond 300 x its static deflection (or a NaN) and says it is no result
    out = tmp_path / "out"
    # (run.tolerance = 100 %: the accuracy check, which refuses this step first, is told to let it run)
    # (the tied wheel: under the unilateral contact this run hops 18 times and stays bounded, a 97 mm midspan
    # peak that the guard's 0.662 m lets through; run.tolerance = 100 % and run.verify = "off" turn off what
    # would refuse it)
    rc, stdout, err = vbcs(capsys, "run", CASE1, "--set", "vehicle.k=1e9", "--set", "bridge.mass_per_length=10",
                           "--set", 'handcoded.integrator="cr"', "--set", "run.tolerance=100", "--set", 'run.verify="off"',
                           "--set", 'contact.law="linear"', "--out", out)
    reason = ("the solution diverged at t = 0.0640 s: span1.mid.disp = -1.2e+08, beyond 0.662; likely cause: a step "
              "of dt = 0.001 s too large for the model (cr); reduce run.dt or check the vehicle's stiffnesses")
    assert rc == 2 and err == f"vbcs: error: {reason}\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "diverged" and summary["reason"] == reason and "daf" not in summary


def test_the_accuracy_refusal_names_its_key_and_the_tolerance_loosens_it(capsys, tmp_path):
    """A step too coarse for 2 % (the default) is refused before the first step with the step that holds; a user who
    accepts more says so with run.tolerance, which also moves the step the refusal asks for."""
    args = ["run", CASE1, "--set", "vehicle.k=1e9", "--set", "bridge.mass_per_length=10", "--set",
            'handcoded.integrator="cr"', "--set", 'run.verify="off"', "--out", tmp_path / "a"]  # the a-priori rules
    rc, _, err = vbcs(capsys, *args)
    assert rc == 2 and err.count("\n") == 1 and err.startswith(f"vbcs: error: {CASE1}: run.dt: 0.001 s is too coarse "
                                                                 "for a 2 % accurate run")
    assert err.endswith("(every rule holds there; or accept more: run.tolerance)\n") and not (tmp_path / "a").exists()
    need = float(err.split("use dt <= ")[1].split(" s")[0])
    rc, _, err2 = vbcs(capsys, *args[:-2], "--set", "run.tolerance=0.5", "--out", tmp_path / "b")
    assert rc == 2 and "for a 0.5 % accurate run" in err2
    # dt ~ sqrt(tol); both advised steps rounded down to 3 digits (at most 1 % each)
    assert float(err2.split("use dt <= ")[1].split(" s")[0]) == pytest.approx(need / 2, rel=1e-2)


@pytest.mark.parametrize("key,value,cap", [("hybrid.stroke_limit", "1e30", "2 m"), ("hybrid.velocity_limit", "11", "10 m/s"),
                                           ("hybrid.acceleration_limit", "1e5", "10000 m/s^2"),
                                           ("hybrid.force_limit", "1e9", "1e8 N"), ("hybrid.tracking_limit", "3", "2 m"),
                                           ("lab.stroke_limit", "5", "2 m")])
def test_interlock_limits_beyond_any_actuator_are_refused(capsys, tmp_path, key, value, cap):
    """An interlock limit of 1e30 m is no interlock: with every limit that wide a PID gain of 1e30 once sent
    2.4e25 m, and the safe ramp from there could not end at rest. Limits are capped at what a lab actuator can be."""
    rc, _, err = vbcs(capsys, "hybrid", CASE1, "--no-reference", "--set", f"{key}={value}", "--out", tmp_path / "o")
    assert rc == 2 and err.startswith(f"vbcs: error: {CASE1}: {key}: expected at most {cap}, got ")
    assert err.count("\n") == 1 and float(err.split("got ")[1]) == float(value)
    assert not (tmp_path / "o").exists()


def test_a_reader_that_goes_away_is_no_error():
    """`vbcs keys | head`: the pipe closes early (here: a reader that exits at once, so the first write
    fails); no traceback, no error line."""
    r = subprocess.run(f"'{sys.executable}' -m vbcs_mb.cli keys | true; echo ${{PIPESTATUS[0]}}", shell=True,
                       executable="/bin/bash", capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.stderr == "" and r.stdout.strip() == "0"
