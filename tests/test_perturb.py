"""Robustness runs: draws of the [perturb] ranges (studies/draws.py), run on the sweep machinery (studies/perturb.py)."""

import doctest
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from vbcs_mb.errors import ScenarioError, VbcsError
from vbcs_mb.scenario.loader import load
from vbcs_mb.studies import draws as draws_module
from vbcs_mb.studies import perturb
from vbcs_mb.studies.draws import as_overrides, draws, plan_draws
from vbcs_mb.studies.perturb import perturbed, spread
from vbcs_mb.sweep.grid import SweepError

CASE1 = ROOT / "scenarios/case1.toml"
EXAMPLES = int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "40"))


def test_doctests_pass():
    for module in (perturb, draws_module):
        assert doctest.testmod(module).failed == 0, module.__name__


bounds = st.tuples(st.floats(-1e6, 1e6), st.floats(0, 1e6)).map(lambda t: (t[0], t[0] + t[1]))


@settings(max_examples=EXAMPLES, deadline=None, derandomize=True)
@given(st.dictionaries(st.sampled_from(["vehicle.k", "vehicle.mass", "hybrid.servo_area", "run.speed_kmh"]), bounds,
                       min_size=1), st.integers(1, 30), st.integers(0, 2**31))
def test_draws_are_uniform_within_the_ranges_and_reproducible(ranges, n, seed):
    d = draws(ranges, n, seed)
    assert len(d) == n and all(set(x) == set(ranges) for x in d)
    for x in d:
        for k, (lo, hi) in ranges.items():
            assert lo <= x[k] <= hi
    assert d == draws(ranges, n, seed)  # same seed, same draws
    assert d[: n // 2] == draws(ranges, max(n // 2, 1), seed)[: n // 2]  # more draws extend, never change, fewer


def test_draws_have_the_uniform_moments():
    d = np.array([x["k"] for x in draws({"k": (2.0, 5.0)}, 4000, seed=11)])
    # mean (lo + hi) / 2 = 3.5 with standard error 3 / sqrt(12 * 4000) = 0.0137: 4 standard errors
    assert abs(d.mean() - 3.5) < 4 * 3 / np.sqrt(12 * 4000)
    # variance (hi - lo)^2 / 12 = 0.75; its standard error for a uniform is 0.75 sqrt(0.8 / 4000) = 0.0106
    assert abs(d.var() - 0.75) < 4 * 0.0106
    assert d.min() >= 2.0 and d.max() <= 5.0
    other = np.array([x["k"] for x in draws({"k": (2.0, 5.0)}, 4000, seed=12)])
    assert not np.allclose(d, other)


def test_bad_draw_requests_are_refused():
    with pytest.raises(VbcsError, match=r"--perturb: expected a whole number of draws in 1..10000, got 0"):
        draws({"k": (1.0, 2.0)}, 0)
    with pytest.raises(VbcsError, match=r"--perturb-seed: expected a whole number >= 0, got -1"):
        draws({"k": (1.0, 2.0)}, 3, seed=-1)
    with pytest.raises(VbcsError, match="nothing to perturb"):
        draws({}, 3)


@pytest.mark.parametrize("item, message", [
    ("perturb.vehicle.kk=[1, 2]", "perturb.vehicle.kk: unknown key 'vehicle.kk', did you mean 'vehicle.k'?"),
    ("perturb.vehicle.k=[2e6, 1e6]", "perturb.vehicle.k: expected low <= high, got [2000000.0, 1000000.0]"),
    ("perturb.vehicle.k=[-1, 2]", "perturb.vehicle.k: expected a positive number in N/m, got -1"),
    ("perturb.vehicle.k=3", "perturb.vehicle.k: expected [low, high] in N/m or {dist = \"normal\", mean = ..., "
                            "sigma = ...}, got 3"),
    ('perturb.vehicle.k={dist="normal", mean=1e6}', "perturb.vehicle.k: expected {dist = \"normal\", mean = ..., "
                                                    "sigma = ...} (in N/m), got"),
    ('perturb.vehicle.k={dist="normal", mean=-1e6, sigma=1}', "perturb.vehicle.k.mean: expected a positive number"),
    ('perturb.vehicle.k={dist="normal", mean=1e6, sigma=0}', "perturb.vehicle.k.sigma: expected a positive number "
                                                            "in N/m, got 0"),
    ('perturb.vehicle.k={dist="cauchy", mean=1e6, sigma=1}', "perturb.vehicle.k: expected {dist = \"normal\""),
    ("perturb.hybrid.compensation=[1, 2]", "only a number can be drawn; hybrid.compensation is a choice key"),
    ("perturb.bridge.spans=[1, 2]", "only a number can be drawn; bridge.spans is a int key"),
    ("perturb.nowhere.k=[1, 2]", "perturb.nowhere.k: expected a scenario key \"section.key\""),
])
def test_bad_ranges_name_the_key(item, message):
    with pytest.raises(ScenarioError) as e:
        load(CASE1, [item])
    assert message in str(e.value) and str(e.value).startswith(str(CASE1))


def test_normal_draws_have_the_benchmarks_moments_and_keep_the_uniform_ones():
    spec = {"a3": {"dist": "normal", "mean": 3.3, "sigma": 1.3}, "k": (1.0, 2.0)}
    d = draws(spec, 4000, seed=5)
    a3, k = np.array([x["a3"] for x in d]), np.array([x["k"] for x in d])
    # 4000 draws: the sample mean within 4 standard errors (0.08), the std within 5 % (its standard error 1.1 %)
    assert abs(a3.mean() - 3.3) < 4 * 1.3 / np.sqrt(4000) and a3.std() == pytest.approx(1.3, rel=0.05)
    assert (a3 < 0).mean() == pytest.approx(0.0056, abs=0.004)  # Phi(-3.3 / 1.3): the benchmark's a3 < 0 in 0.56 %
    assert k.min() >= 1.0 and k.max() <= 2.0
    # a normal key does not change the uniform draws of the others
    assert [x["k"] for x in d[:5]] == [x["k"] for x in draws({**spec, "a3": (0.0, 1.0)}, 5, seed=5)]
    # a value the key's rule refuses is drawn again: a truncated normal
    pos = draws({"a3": spec["a3"]}, 2000, seed=5, accept=lambda key, v: v > 0)
    assert min(x["a3"] for x in pos) > 0


def test_normal_ranges_load_and_plan(tmp_path):
    sets = ['perturb.vehicle.k={dist="normal", mean=1.595e6, sigma=1.5e6}']  # sigma ~ mean: negative draws
    r = load(CASE1, sets).section("perturb")
    assert r["vehicle.k"] == {"dist": "normal", "mean": 1.595e6, "sigma": 1.5e6}
    plan = plan_draws(CASE1, 40, seed=1, overrides=sets, out=tmp_path)
    k = [dict(p.values)["vehicle.k"] for p in plan.points]
    assert min(k) > 0 and len(set(k)) == 40  # every draw a valid scenario (negative ones drawn again)


def test_perturb_alone_is_twenty_draws():
    from vbcs_mb.cli import parser

    args = parser("hybrid").parse_args(["hybrid", str(CASE1), "--perturb"])
    assert args.perturb == 20 == perturb.DEFAULT_DRAWS
    assert parser("hybrid").parse_args(["hybrid", str(CASE1), "--perturb", "3"]).perturb == 3


def test_shipped_ranges_are_the_benchmark_spreads():
    # uniform half-width sqrt(3) sigma: a3 = 3.3 +- sqrt(3) 1.3 1/s, tau_v +- sqrt(3) 1.65 %, k +- sqrt(3) 4.2 %
    r = load(CASE1).section("perturb")
    beta, V = 6.9e8, 2.0e-3
    a3 = [4 * beta * c / V for c in r["hybrid.servo_leakage"]]
    assert a3 == pytest.approx([3.3 - np.sqrt(3) * 1.3, 3.3 + np.sqrt(3) * 1.3], rel=1e-4)
    tv = 1 / 630
    assert r["hybrid.servo_valve_time"] == pytest.approx([tv * (1 - np.sqrt(3) * 0.0165), tv * (1 + np.sqrt(3) * 0.0165)],
                                                         rel=1e-3)
    s = np.sqrt(3) * 50e3 / 1190e3
    assert r["vehicle.k"] == pytest.approx([1.595e6 * (1 - s), 1.595e6 * (1 + s)], rel=1e-4)


def test_spread_hand_values():
    rows = [{"J2": 1.0, "J3": "x"}, {"J2": 2.0}, {"J2": 6.0, "J3": float("nan")}]
    s = spread(rows, ["J2", "J3"])
    assert s["J2"] == {"n": 3, "mean": 3.0, "std": pytest.approx(np.sqrt(7.0)), "min": 1.0, "max": 6.0}
    assert s["J3"] == {"n": 0, "mean": None, "std": None, "min": None, "max": None}


def test_plan_of_draws(tmp_path):
    plan = plan_draws(CASE1, 3, seed=2, overrides=['hybrid.actuator="servo_hydraulic"'], out=tmp_path)
    assert plan.kind == "hybrid" and plan.keys == ["hybrid.servo_leakage", "hybrid.servo_valve_time", "vehicle.k"]
    assert plan.columns[:4] == plan.keys + ["seed"] and "J4" in plan.columns
    d = draws({k: tuple(v) for k, v in load(CASE1).section("perturb").items()}, 3, 2)
    for p, x in zip(plan.points, d):
        assert p.overrides == ('hybrid.actuator="servo_hydraulic"', *as_overrides(x))
        assert p.id.startswith(f"draw={p.index}-")
    assert [p.id for p in plan_draws(CASE1, 3, seed=2, overrides=['hybrid.actuator="servo_hydraulic"'],
                                     out=tmp_path).points] == [p.id for p in plan.points]
    with pytest.raises(SweepError, match="--set vehicle.k is also drawn by"):
        plan_draws(CASE1, 2, overrides=["vehicle.k=1e6"])
    with pytest.raises(SweepError, match=r"--perturb needs ranges: a \[perturb\] section"):
        plan_draws(ROOT / "scenarios/hslm_a1.toml", 2)


def test_perturbed_runs_use_the_draws_and_report_the_spread(tmp_path):
    # the draws and the nominal on the same loop: Eq. 15's inverse, nothing identified (the nominal's helper
    # runs without a plant file; the designed default has the roughness' preview, J2 10 % against 33 %)
    sets = ['hybrid.actuator="servo_hydraulic"', "run.t_end=0.3", 'hybrid.compensation="inverse"', 'hybrid.plant_file=""']
    r = perturbed(CASE1, 2, seed=1, overrides=sets, out=tmp_path, workers=0)
    assert r["completed"] == 2 and not r["failed"] and set(r["spread"]) == set(perturb.CRITERIA)
    for row in r["rows"]:
        point = json.loads((tmp_path / "runs" / row["id"] / "point.json").read_text())
        assert f"vehicle.k={row['vehicle.k']!r}" in point["overrides"]  # the run was made with its draw
        summary = json.loads((tmp_path / "runs" / row["id"] / "summary.json").read_text())
        assert summary["criteria"]["actuators"]["act1"]["J2"] == row["J2"]
    # different specimens and valves: different results, each within 5 % of the nominal lab's J2 (the draws span
    # the benchmark's spreads, which move J2 by ~0.1 % of itself: docs/actuator-csi.md)
    from conftest import hybrid

    nominal = hybrid(CASE1, sets, "handcoded", tmp_path / "nominal", reference=False)["tracking"]["act1"]["J2"]
    assert r["rows"][0]["J2"] != r["rows"][1]["J2"]
    assert all(abs(row["J2"] / nominal - 1) < 0.05 for row in r["rows"]), (nominal, [row["J2"] for row in r["rows"]])
    saved = json.loads((tmp_path / "perturb.json").read_text())
    assert saved["spread"]["J2"]["n"] == 2 and saved["ranges"]["vehicle.k"] == [1.4789e6, 1.7111e6]


def test_cli_perturb_refuses_in_one_line(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "hybrid", str(ROOT / "scenarios/hslm_a1.toml"),
                          "--perturb", "2", "--out", str(tmp_path)], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "--perturb needs ranges" in run.stderr
    run = subprocess.run([sys.executable, "-m", "vbcs_mb.cli", "hybrid", str(CASE1), "--perturb", "2", "--site",
                          "udp://127.0.0.1:9", "--out", str(tmp_path)], capture_output=True, text=True, env=env,
                         timeout=120)
    assert run.returncode == 2 and "does not take --site" in run.stderr


@pytest.mark.heavy
def test_csi_tables_regenerate_in_one_call(tmp_path):
    from vbcs_mb.studies.csi_tables import run_csi_tables

    text = run_csi_tables(ROOT / "scenarios", tmp_path, cases=("case1",), draws=2, workers=0,
                          overrides=["run.t_end=0.3"])
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith(("| compensator", "| ---"))]
    assert len(rows) == 12  # 4 compensators x (Eq. 15, CSI, CSI perturbed)
    assert (tmp_path / "csi-tables.md").read_text() == text
    cells = {tuple(c.strip() for c in line.strip("|").split("|")[:2]): line for line in rows}
    assert "± " in cells[("inverse", "CSI, perturbed (2)")] and "stopped" not in text
    # inverse compensation lands the structure closer to the reference than none under either actuator
    # (the midspan RMSD, the 8th cell)
    rmsd = {k: float(v.strip("|").split("|")[7]) for k, v in cells.items() if "perturbed" not in k[1]}
    assert rmsd[("inverse", "Eq. 15")] < rmsd[("none", "Eq. 15")] and rmsd[("inverse", "CSI")] < rmsd[("none", "CSI")]
