"""vbcs sweep: LIST parsing, the grid, sweep.csv, resume, process pool vs Dask, DAF, HSLM trains.

Coarse settings throughout (Case 1, 10 elements per span) so the file runs in well
under a minute on the 2-core machine.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from vbcs_mb.cli.sweep import main as sweep_main
from vbcs_mb.errors import ScenarioError
from vbcs_mb.scenario.loader import load
from vbcs_mb.sweep import SweepError, expand, parse_values
from vbcs_mb.sweep.core import plan, read_csv, run_sweep
from vbcs_mb.vehicle.hslm import TRAINS, axles
from reproduce import run_files

ROOT = Path(__file__).resolve().parents[1]
CASE1 = ROOT / "scenarios" / "case1.toml"
HSLM = ROOT / "scenarios" / "hslm_a1.toml"
COARSE = ["bridge.elements_per_span=10"]
SMOOTH = COARSE + ['roughness.class="none"']
COLUMNS = ["run.speed_kmh", "seed", "daf", "peak_midspan_disp", "peak_midspan_acc", "max_deck_acceleration_30hz",
           "min_contact_force_ratio", "separations", "airborne_time", "unloading_ratio_max", "est_error", "verified_dt",
           "wall_time", "status", "run_id"]


def _strip(rows):
    """sweep.csv rows without the wall time (the one column that differs between executions)."""
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


# --------------------------------------------------------------------------- LIST parsing
@pytest.mark.parametrize("text, expected", [
    ("80,100,120", [80, 100, 120]),
    ("100:300:50", [100, 150, 200, 250, 300]),
    ("100:290:50", [100, 150, 200, 250]),  # stop off the grid: not included
    ("-1:1:1", [-1, 0, 1]),
    ("7", [7]),
    ("0.5, 1e3", [0.5, 1000.0]),
    ("1.5:2.5:0.5", [1.5, 2.0, 2.5]),
    ("A1,a2", ["A1", "a2"]),
    ('"none",paper', ["none", "paper"]),
    ("true,false", [True, False]),
])
def test_parse_values(text, expected):
    got = parse_values(text)
    assert got == expected
    assert [type(v) for v in got] == [type(v) for v in expected]


def test_range_is_decimal_exact_and_includes_stop():
    v = parse_values("0:1:0.1")
    assert len(v) == 11 and v[-1] == 1.0 and v[3] == 0.3  # not 0.30000000000000004
    assert parse_values("0.1:0.35:0.1") == [0.1, 0.2, 0.3]


@pytest.mark.parametrize("text, message", [
    ("", "--values '': expected comma-separated values or start:stop:step"),
    ("1:2", "--values '1:2': a range is start:stop:step, got 2 fields"),
    ("1:2:3:4", "--values '1:2:3:4': a range is start:stop:step, got 4 fields"),
    ("1:x:1", "--values '1:x:1': start, stop and step must be numbers, got 'x'"),
    ("1:inf:1", "--values '1:inf:1': start, stop and step must be finite numbers, got 'inf'"),
    ("1:5:0", "--values '1:5:0': the step must be positive, got 0"),
    ("1:5:-1", "--values '1:5:-1': the step must be positive, got -1"),
    ("5:1:1", "--values '5:1:1': stop 1 is below start 5"),
    ("1,,2", "--values '1,,2': empty value at position 2"),
    ("100,150,100.0", "--values '100,150,100.0': value 100.0 appears twice"),
    ("0:20000:1", "--values '0:20000:1': 20001 values, more than the limit of 10000"),
])
def test_parse_values_errors(text, message):
    with pytest.raises(SweepError) as e:
        parse_values(text)
    assert str(e.value) == message


@pytest.mark.parametrize("args, message", [
    (["--param", "run.speed_kmh", "--values", "1:x:1"],
     "vbcs: error: --values '1:x:1': start, stop and step must be numbers, got 'x'"),
    (["--param", "run.speed_kmh", "--param", "run.dt", "--values", "100"],
     "vbcs: error: each --param needs one --values (got 2 --param and 1 --values)"),
    (["--param", "speed_kmh", "--values", "100"],
     "vbcs: error: --param 'speed_kmh': expected section.key, e.g. run.speed_kmh"),
    (["--param", "run.speed_kmh", "--values", "100", "--param", "run.speed_kmh", "--values", "120"],
     "vbcs: error: --param run.speed_kmh is given twice"),
    (["--seeds", "0"], "vbcs: error: --seeds: expected a positive whole number, got 0"),
    ([], "vbcs: error: nothing to sweep: give --param KEY --values LIST and/or --seeds N"),
    (["--param", "roughness.seed", "--values", "1,2", "--seeds", "2"],
     "vbcs: error: --seeds sets roughness.seed: do not also --param or --set it"),
    (["--param", "run.speed_kmh", "--values", "100", "--set", "run.speed_kmh=90"],
     "vbcs: error: --param run.speed_kmh is also given with --set"),
    (["--param", "run.speed_kmh", "--values", "100,-5"],
     f"vbcs: error: {CASE1}: run.speed_kmh: expected a positive number in km/h, got -5.0"),
])
def test_cli_errors_are_one_line(args, message, tmp_path, capsys):
    rc = sweep_main([str(CASE1), *args, "--out", str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err == message + "\n"
    assert not (tmp_path / "s" / "runs").exists()


def test_unknown_key_names_the_close_one(tmp_path, capsys):
    rc = sweep_main([str(CASE1), "--param", "run.sped_kmh", "--values", "100", "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "did you mean 'speed_kmh'" in err


# --------------------------------------------------------------------------- grid
def test_grid_expansion_order_seeds_and_overrides():
    pts = expand([("run.speed_kmh", [100, 200]), ("vehicle.k", [1e6, 2e6])], seeds=3, base_overrides=["a.b=1"])
    assert len(pts) == 12
    assert [p.index for p in pts] == list(range(12))
    assert [(p.values[0][1], p.values[1][1], p.seed) for p in pts[:4]] == [
        (100, 1e6, 0), (100, 1e6, 1), (100, 1e6, 2), (100, 2e6, 0)]
    assert pts[5].overrides == ("a.b=1", "run.speed_kmh=100", "vehicle.k=2000000.0", "roughness.seed=2")
    strs = expand([("vehicle.train", ["A1", "A2"])], seeds=None)
    assert [p.overrides for p in strs] == [('vehicle.train="A1"',), ('vehicle.train="A2"',)] and strs[0].seed is None


def test_plan_ids_are_unique_and_content_addressed(tmp_path):
    a = plan(CASE1, [("run.speed_kmh", [100, 150]), ("vehicle.c", [0, 1000])], seeds=2, overrides=COARSE,
             out=tmp_path)
    assert len(a.points) == 8 and len({p.id for p in a.points}) == 8
    assert a.points[0].id.startswith("speed_kmh=100_c=0_seed=0-")
    b = plan(CASE1, [("run.speed_kmh", [150, 200]), ("vehicle.c", [1000])], seeds=2, overrides=COARSE, out=tmp_path)
    same = [p for p in a.points if p.values == (("run.speed_kmh", 150), ("vehicle.c", 1000))]
    assert [p.id for p in same] == [p.id for p in b.points[:2]]  # the same run, whatever grid it is in
    other = plan(CASE1, [("run.speed_kmh", [150])], overrides=COARSE, out=tmp_path, engine="exudyn")
    assert other.points[0].id not in {p.id for p in a.points}
    assert other.points[0].scenario_seed == 1  # no --seeds: the scenario's own roughness.seed


# --------------------------------------------------------------------------- sweep.csv, plots, resume
@pytest.fixture(scope="module")
def seeded(tmp_path_factory):
    out = tmp_path_factory.mktemp("seeded")
    pl = plan(CASE1, [("run.speed_kmh", [100, 150, 200])], seeds=3, overrides=COARSE, out=out)
    res = run_sweep(pl, workers=0, progress=False)
    from vbcs_mb.sweep.plots import plot

    res.plots = plot(out)
    return pl, res


def test_sweep_csv_columns_and_values(seeded):
    pl, res = seeded
    assert res.executed == 9 and res.skipped == 0 and res.failed == 0
    rows = read_csv(res.csv)
    assert list(rows[0]) == COLUMNS
    assert [(r["run.speed_kmh"], r["seed"]) for r in rows] == [(v, s) for v in ("100", "150", "200")
                                                                for s in ("0", "1", "2")]
    for r, p in zip(rows, pl.points):
        assert r["status"] == "ok" and r["run_id"] == p.id
        s = json.loads((pl.out / "runs" / p.id / "summary.json").read_text())
        assert s["seed"] == int(r["seed"]) and s["scenario_sha256"] == p.digest
        assert float(r["daf"]) == s["daf"]
        assert float(r["peak_midspan_disp"]) == s["peaks"]["span1.mid.disp"]
        assert float(r["peak_midspan_acc"]) == s["peaks"]["span1.mid.acc"]
        assert float(r["max_deck_acceleration_30hz"]) == s["max_deck_acceleration_30hz"]
        assert float(r["min_contact_force_ratio"]) == s["min_contact_force_ratio"]
        assert float(r["wall_time"]) > 0
        assert (pl.out / "runs" / p.id / "timeseries.csv").is_file()
    # different seeds, different roughness, different responses
    assert len({r["daf"] for r in rows[:3]}) == 3
    assert not list(pl.out.glob("*.tmp"))


def test_plots_are_written(seeded):
    _, res = seeded
    assert [p.name for p in res.plots] == ["daf.png", "deck_acceleration.png"]
    for p in res.plots:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_resume_skips_finished_runs(tmp_path):
    pl = plan(CASE1, [("run.speed_kmh", [100, 150, 200, 250])], overrides=COARSE, out=tmp_path)
    ran = []
    first = run_sweep(pl, workers=0, progress=False, on_row=lambda p, r: ran.append(p.id))
    assert first.executed == 4 and len(ran) == 4
    before = read_csv(first.csv)
    ran.clear()
    again = run_sweep(pl, workers=0, progress=False, on_row=lambda p, r: ran.append(p.id))
    assert again.executed == 0 and again.skipped == 4 and ran == []
    assert read_csv(again.csv) == before
    # a crash (no summary) and a Ctrl-C (interrupted summary): exactly those two run again
    a, b = pl.points[1], pl.points[3]
    (tmp_path / "runs" / a.id / "summary.json").unlink()
    s = json.loads((tmp_path / "runs" / b.id / "summary.json").read_text())
    s["status"], s["reason"] = "interrupted", "SIGINT"
    (tmp_path / "runs" / b.id / "summary.json").write_text(json.dumps(s))
    third = run_sweep(pl, workers=0, progress=False, on_row=lambda p, r: ran.append(p.id))
    assert third.executed == 2 and third.skipped == 2 and sorted(ran) == sorted([a.id, b.id])
    after = read_csv(third.csv)
    assert _strip(after) == _strip(before)


def test_resume_through_the_cli_and_a_failed_run(tmp_path, capsys):
    args = [str(CASE1), "--param", "run.t_end", "--values", "0.0001,0.3", "--set", COARSE[0], "--out", str(tmp_path),
            "--workers", "0", "--quiet"]
    assert sweep_main(args) == 1  # t_end < dt: that run fails, the other one is done
    out = capsys.readouterr()
    assert "2 runs: 2 run now, 0 already finished, 1 failed" in out.out
    assert out.err.count("\n") == 1 and "expected at least one step" in out.err
    rows = read_csv(tmp_path / "sweep.csv")
    assert [r["status"] for r in rows] == ["failed", "ok"] and rows[0]["daf"] == ""
    assert (tmp_path / "runs" / rows[0]["run_id"] / "error.txt").is_file()
    assert sweep_main(args) == 1
    assert "2 runs: 1 run now, 1 already finished, 1 failed" in capsys.readouterr().out


def test_registered_as_vbcs_subcommand(tmp_path, capsys):
    from vbcs_mb import cli

    assert "vbcs_mb.cli.sweep" in cli.PLUGINS
    rc = cli.main(["sweep", str(CASE1), "--param", "run.speed_kmh", "--values", "120", "--set", COARSE[0],
                   "--out", str(tmp_path), "--workers", "0", "--quiet", "--no-plots", "--no-timeseries"])
    assert rc == 0
    assert "1 runs: 1 run now" in capsys.readouterr().out
    (run,) = (tmp_path / "runs").iterdir()
    assert (run / "summary.json").is_file() and not (run / "timeseries.csv").exists()
    assert cli.main(["sweep", str(CASE1), "--param", "run.speed_kmh", "--values", "1:2"]) == 2


# --------------------------------------------------------------------------- executors
def test_dask_local_cluster_gives_the_process_pool_values(tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    axes = [("run.speed_kmh", [100, 180])]
    pool = plan(CASE1, axes, seeds=2, overrides=COARSE, out=tmp_path / "pool")
    res_pool = run_sweep(pool, workers=2, progress=False)
    assert res_pool.executed == 4 and res_pool.failed == 0
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster:
        rc = sweep_main([str(CASE1), "--param", "run.speed_kmh", "--values", "100,180", "--seeds", "2",
                         "--set", COARSE[0], "--out", str(tmp_path / "dask"), "--scheduler",
                         cluster.scheduler_address, "--quiet", "--no-plots"])
    assert rc == 0
    here = run_sweep(plan(CASE1, axes, seeds=2, overrides=COARSE, out=tmp_path / "here"), workers=0, progress=False)
    tables = [read_csv(tmp_path / d / "sweep.csv") for d in ("pool", "dask", "here")]
    assert len(tables[0]) == 4 and all(r["status"] == "ok" for r in tables[0])
    assert _strip(tables[0]) == _strip(tables[1]) == _strip(tables[2])
    assert here.executed == 4
    # bit-identical: every run's summary (all but its timing) and time series, on all three executors
    for r in tables[0]:
        files = [run_files(tmp_path / d / "runs" / r["run_id"]) for d in ("pool", "dask", "here")]
        assert files[0] == files[1] == files[2], r["run_id"]


# --------------------------------------------------------------------------- DAF vs an independent solution
@pytest.mark.heavy
def test_case1_daf_matches_modal_reference(tmp_path):
    from modal_reference import solve

    speeds = [80, 190, 300]
    pl = plan(CASE1, [("run.speed_kmh", speeds)], overrides=SMOOTH, out=tmp_path)
    res = run_sweep(pl, workers=0, progress=False)
    assert res.failed == 0
    rows = read_csv(res.csv)
    m, g, L, EI = 5750.0, 9.81, 25.0, 8.323e9
    static = m * g * L**3 / (48 * EI)  # quasi-static midspan peak of one force on one span
    for r in rows:
        setup = load(CASE1, SMOOTH + [f"run.speed_kmh={r['run.speed_kmh']}"]).to_setup()
        t = np.arange(setup.n_steps + 1) * setup.dt
        ref = solve(setup.vehicle, setup.bridge, setup.speed, None, t, modes=40)
        daf_ref = float(np.max(np.abs(ref["span1.mid.disp"]))) / static
        assert abs(float(r["daf"]) / daf_ref - 1) < 0.01, (r["run.speed_kmh"], r["daf"], daf_ref)
    assert len({r["daf"] for r in rows}) == 3


# --------------------------------------------------------------------------- HSLM-A
# (axles, total kN, first-to-last axle m) from EN 1991-2 Table E.1: 2N + 14 axles of P
HSLM_EXPECTED = {
    "A1": (50, 8500, 397.525), "A2": (48, 9600, 398.525), "A3": (46, 8280, 397.525), "A4": (44, 8360, 394.525),
    "A5": (42, 7140, 389.525), "A6": (40, 7200, 382.525), "A7": (40, 7600, 397.525), "A8": (38, 7220, 387.525),
    "A9": (36, 7560, 375.525), "A10": (36, 7560, 388.525),
}


@pytest.mark.parametrize("train", list(HSLM_EXPECTED))
def test_hslm_axle_count_and_total_load(train):
    n, total_kn, length = HSLM_EXPECTED[train]
    loads, positions = axles(train)
    assert len(loads) == len(positions) == n
    assert math.isclose(sum(loads), total_kn * 1e3)
    assert positions[0] == 0.0 and all(np.diff(positions) < 0)
    assert math.isclose(-positions[-1], length, abs_tol=1e-9)
    N, D, d, _ = TRAINS[train]
    gaps = -np.diff(positions)
    assert np.allclose(gaps[:3], [3.0, 11.0, 3.0]) and np.isclose(gaps[3], 3.525)  # power car, then end coach
    assert np.allclose(gaps[4], d) and np.allclose(gaps[-5], d)
    jacobs = -(np.array(positions[6:6 + 2 * (N + 1):2]) + np.array(positions[7:7 + 2 * (N + 1):2])) / 2
    assert np.allclose(np.diff(jacobs), D)  # intermediate coaches of length D
    assert np.allclose(-np.array(positions)[::-1] - length, np.array(positions))  # symmetric train


def test_hslm_model_in_a_scenario():
    s = load(HSLM, ["vehicle.train=a10"])  # case-insensitive choice
    assert s["vehicle.train"] == "A10"
    v = s.to_setup().vehicle
    assert len(v.contacts) == 36 and math.isclose(sum(c.load for c in v.contacts), 7560e3)
    with pytest.raises(ScenarioError) as e:
        load(HSLM, ["vehicle.train=A11"])
    assert str(e.value).endswith("vehicle.train: expected one of A1, A2, A3, A4, A5, A6, A7, A8, A9, A10, got 'A11'")


def test_run_status_reads_both_summary_schemas():
    """Today's flat summary ("interrupted": signal or null) and the coming one ("status", "reason")."""
    from vbcs_mb.sweep.worker import row_status, stop_reason

    cases = [({"interrupted": None}, "ok", ""), ({"interrupted": "SIGINT"}, "interrupted", "SIGINT"),
             ({"status": "complete"}, "ok", ""), ({"status": "interrupted", "reason": "SIGTERM"}, "interrupted", "SIGTERM"),
             ({"status": "diverged", "reason": "midspan not finite at t = 1.2 s"}, "failed",
              "midspan not finite at t = 1.2 s"), ({"status": "failed"}, "failed", "failed")]
    for summary, status, reason in cases:
        assert (row_status(summary), stop_reason(summary)) == (status, reason), summary


SCRIPT = """
from vbcs_mb.sweep.core import plan, run_sweep
p = plan({case1!r}, [("run.speed_kmh", [60, 80])], overrides={coarse!r}, out={out!r})
res = run_sweep(p, workers=2, progress=False)
print("runs", res.executed, "failed", res.failed)
"""


@pytest.mark.parametrize("how", ["script", "stdin"])
def test_a_pool_sweep_from_a_plain_script_without_a_main_guard_runs(tmp_path, how):
    # spawned workers must not re-run the caller's script (it would start the sweep again in each)
    import subprocess
    import sys

    code = SCRIPT.format(case1=str(CASE1), coarse=[*COARSE, "roughness.class=none", "run.verify=off"],
                         out=str(tmp_path / "out"))
    (tmp_path / "sweep_it.py").write_text(code)
    args, stdin = ([sys.executable, "sweep_it.py"], None) if how == "script" else ([sys.executable, "-"], code)
    p = subprocess.run(args, input=stdin, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and p.stdout.strip().splitlines()[-1] == "runs 2 failed 0", p.stdout + p.stderr[-2000:]
    assert "bootstrapping phase" not in p.stderr


def test_a_sweep_result_as_a_dataframe_has_a_row_per_point_with_its_swept_values(tmp_path):
    p = plan(CASE1, [("run.speed_kmh", [60, 80])], seeds=2,
             overrides=[*COARSE, "roughness.class=A", "run.verify=off"], out=tmp_path)
    res = run_sweep(p, workers=0, progress=False)
    df = res.to_dataframe()
    rows = read_csv(tmp_path / "sweep.csv")
    assert list(df["run.speed_kmh"]) == [60, 60, 80, 80] and list(df["seed"]) == [0, 1, 0, 1]
    assert list(df.columns) == list(rows[0])
    assert [int(r["seed"]) for r in rows] == list(df["seed"]) and list(df["run_id"]) == [r["run_id"] for r in rows]
    assert list(df["status"]) == ["ok"] * 4
    assert np.allclose(df["daf"], [float(r["daf"]) for r in rows], rtol=1e-12)
