"""`vbcs envelope` and `vbcs sweep --fast`: the EN 1991-2 HSLM check in seconds, and its refusals."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from vbcs_mb import cli
from vbcs_mb.cli.sweep import main as sweep_main
from vbcs_mb.sweep import envelope
from vbcs_mb.sweep.core import read_csv

ROOT = Path(__file__).resolve().parents[1]
HSLM = ROOT / "scenarios" / "hslm_a1.toml"
CASE1 = ROOT / "scenarios" / "case1.toml"
SWEEP_COLUMNS = ["seed", "daf", "peak_midspan_disp", "peak_midspan_acc", "max_deck_acceleration_30hz",
                 "min_contact_force_ratio", "est_error", "verified_dt", "wall_time", "status", "run_id"]


def test_envelope_is_the_maximum_over_the_trains(tmp_path, capsys):
    rc = cli.main(["envelope", str(HSLM), "--trains", "A1,A3,A7", "--speeds", "255:275:10", "--out", str(tmp_path),
                   "--quiet"])
    out = capsys.readouterr().out
    assert rc == 0 and out.startswith("envelope: 9 crossings in ")
    rows = read_csv(tmp_path / "sweep.csv")
    assert list(rows[0]) == ["vehicle.train", "run.speed_kmh"] + SWEEP_COLUMNS
    assert [(r["vehicle.train"], r["run.speed_kmh"]) for r in rows] == [
        (t, v) for t in ("A1", "A3", "A7") for v in ("255", "265", "275")]
    assert all(r["status"] == "ok" for r in rows)
    env = read_csv(tmp_path / "envelope.csv")
    assert [e["run.speed_kmh"] for e in env] == ["255.0", "265.0", "275.0"]
    for e in env:
        at = [r for r in rows if float(r["run.speed_kmh"]) == float(e["run.speed_kmh"])]
        for m in envelope.ENVELOPE:
            top = max(at, key=lambda r: float(r[m]))
            assert float(e[m]) == float(top[m]) and e[f"{m}_train"] == top["vehicle.train"]
    png = (tmp_path / "envelope.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    manifest = json.loads((tmp_path / "sweep.json").read_text())
    assert manifest["engine"] == "modal" and manifest["executor"] == "fast"
    assert not (tmp_path / "runs").exists()


def test_a1_resonates_at_n0_times_its_coach_length(tmp_path):
    """EN 1991-2: a train of regularly spaced axle groups D apart resonates a span of first frequency
    n0 at v = n0 D. HSLM-A1 (D = 18 m) on the 20 m span of scenarios/hslm_a1.toml (FE n0 = 4.06 Hz):
    263 km/h. The deck-acceleration peak over a 1 km/h grid lies within 2 km/h of it (the finite train
    and 1 % damping shift the maximum slightly)."""
    from vbcs_mb.scenario.loader import load
    from vbcs_mb.sweep.fast import Bridges

    setup = load(HSLM).to_setup()
    n0 = float(np.sqrt(Bridges()(setup).k[0]) / (2 * np.pi))
    res = envelope.run(HSLM, ["A1"], list(range(230, 301)), out=tmp_path, plots=False)
    peak = max(res.envelope, key=lambda r: r["max_deck_acceleration_30hz"])
    assert abs(n0 - 4.06) < 0.01
    assert abs(peak["run.speed_kmh"] - n0 * 18.0 * 3.6) <= 2.0, (peak["run.speed_kmh"], n0 * 18.0 * 3.6)
    ends = (res.envelope[0]["max_deck_acceleration_30hz"], res.envelope[-1]["max_deck_acceleration_30hz"])
    assert peak["max_deck_acceleration_30hz"] > 4 * max(ends)  # a resonance: 26 m/s^2 against 3.6 and 6.3


def test_the_fast_path_refuses_a_vehicle_that_is_not_moving_forces(tmp_path, capsys):
    rc = sweep_main([str(CASE1), "--param", "run.speed_kmh", "--values", "100,120", "--fast", "--out",
                     str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err == (f"vbcs: error: {CASE1}: the fast path solves moving-force vehicles only (vehicle 'sdof' has "
                   f"1 bodies and 1 springs); use the general engine: vbcs sweep without --fast\n")
    assert not (tmp_path / "s").exists()


def test_envelope_needs_the_hslm_model(tmp_path, capsys):
    rc = cli.main(["envelope", str(CASE1), "--out", str(tmp_path / "e"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1
    assert err.startswith(f"vbcs: error: {CASE1}: vehicle.model: vbcs envelope runs the HSLM-A trains and needs "
                          f"vehicle.model = \"hslm\", got 'sdof'")
    assert not (tmp_path / "e").exists()


def test_envelope_refuses_to_have_its_own_keys_set(tmp_path, capsys):
    rc = cli.main(["envelope", str(HSLM), "--set", "run.speed_kmh=200", "--out", str(tmp_path), "--quiet"])
    assert rc == 2 and capsys.readouterr().err == (
        "vbcs: error: --set run.speed_kmh: vbcs envelope sets it for every crossing; use --speeds instead\n")
    rc = cli.main(["envelope", str(HSLM), "--trains", "A1,A11", "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "vehicle.train: expected one of A1, A2" in err


def test_sweep_fast_has_the_columns_of_a_sweep(tmp_path, capsys):
    rc = sweep_main([str(HSLM), "--param", "run.speed_kmh", "--values", "200,300", "--set", "vehicle.train=A2",
                     "--fast", "--out", str(tmp_path), "--quiet"])
    assert rc == 0 and "2 runs: 2 run now, 0 already finished, 0 failed" in capsys.readouterr().out
    rows = read_csv(tmp_path / "sweep.csv")
    assert list(rows[0]) == ["run.speed_kmh"] + SWEEP_COLUMNS
    assert [r["status"] for r in rows] == ["ok", "ok"] and float(rows[1]["daf"]) > 1.0
    assert (tmp_path / "daf.png").is_file() and (tmp_path / "deck_acceleration.png").is_file()


def test_sweep_fast_refuses_other_engines_and_executors(tmp_path, capsys):
    base = [str(HSLM), "--param", "run.speed_kmh", "--values", "200", "--fast", "--out", str(tmp_path), "--quiet"]
    assert sweep_main(base + ["--engine", "exudyn"]) == 2
    assert capsys.readouterr().err == ("vbcs: error: --fast solves the runs itself (exact modal superposition); "
                                       "drop --engine exudyn\n")
    assert sweep_main(base + ["--workers", "2"]) == 2
    assert capsys.readouterr().err == "vbcs: error: --fast runs in this process: drop --workers / --scheduler\n"


def test_the_full_en_envelope_in_a_fresh_process(tmp_path):
    """The issue's target: A1-A10 every 5 km/h from 100 to 420 km/h (650 crossings) in <= 20 s on the
    2-core development machine, as a user runs it (a fresh process: imports, 650 set-ups, the
    crossings, the table and the plot): 6.1 s of CPU, 9.2 s wall at load 7.5 and 17-19 s at load 10
    there. The bound here is 60 s, so a machine shared with other jobs does not fail it, while the
    general engine would (650 runs on 2 workers: about 2 min at low load, 10 min at load 10)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "envelope", str(HSLM), "--out", str(tmp_path), "--quiet"],
                       env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
    wall = time.perf_counter() - t0
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("envelope: 650 crossings in ")
    rows = list(csv.DictReader(open(tmp_path / "sweep.csv")))
    assert len(rows) == 650 and all(x["status"] == "ok" for x in rows)
    assert len(read_csv(tmp_path / "envelope.csv")) == 65 and (tmp_path / "envelope.png").is_file()
    assert wall < 60.0, wall


def test_api_envelope_of_a_loaded_scenario_is_the_command_with_its_values(tmp_path):
    import vbcs_mb.api as vb

    sc = vb.load(HSLM, bridge={"damping_ratio": 0.02})
    api = vb.envelope(sc, ["A1", "A2"], [250, 265], out=tmp_path / "api", plots=False)
    cmd = envelope.run(HSLM, ["A1", "A2"], [250, 265], ["bridge.damping_ratio=0.02"], tmp_path / "cmd", plots=False)
    plain = envelope.run(HSLM, ["A1", "A2"], [250, 265], out=tmp_path / "plain", plots=False)
    assert api.envelope == cmd.envelope != plain.envelope  # the damping is kept, and it matters
    assert api.envelope[1]["max_deck_acceleration_30hz"] < plain.envelope[1]["max_deck_acceleration_30hz"]
