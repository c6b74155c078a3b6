"""Output stations (output.stations): bending moment and reactions against beam theory, the
hand-coded engine against Exudyn, the measured mesh check, and the default output untouched."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest
import scipy.sparse.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st_
from engine_contract import EI, L, M, P, setup

from vbcs_mb.analysis import lowpass
from vbcs_mb.bridge import stations as stn
from vbcs_mb.bridge.fe import assemble
from vbcs_mb.bridge.geometry import hermite, locate
from vbcs_mb.bridge.spec import BridgeSpec
from vbcs_mb.engines import make_engine
from vbcs_mb.engines.stationrows import StationRows
from vbcs_mb.errors import ScenarioError
from vbcs_mb.run import simulate
from vbcs_mb.scenario.loader import load_text

FULL_FE = {"handcoded": {"modal_cutoff_hz": 0, "integrator": "cr"}}  # every FE DOF, unconditionally stable


def static(bridge, names, loads):
    """{channel: value} of the stations under static point loads [(x, P down)] on the FE, recovered by the
    hand-coded engine's own probe rows (K_s u + load share for a reaction, EI w'' for a moment)."""
    s = replace(setup(), bridge=bridge)
    s = replace(s, stations=stn.parse(names, bridge))
    beam = assemble(bridge)
    f = np.zeros(beam.n + 1)
    for x, p in loads:
        _, e, xi = locate(bridge, [x])
        np.add.at(f, beam.elem_dofs[e[0]], -p * hermite(xi, beam.h)[0][0])
    u = sla.spsolve(beam.K.tocsc(), f[:-1])
    rows = StationRows(s, beam, None)
    out = {}
    xs, F = np.array([[x for x, _ in loads]]), np.array([[p for _, p in loads]])
    for st, i, q in rows.plan:
        if q is not None:  # static: K_s u (+ the direct share), EI w''
            on, e, xi = locate(bridge, xs)
            r, c = np.nonzero(on)
            share = rows.share(q, (r, c, e[r, c], hermite(xi[r, c], beam.h)[0]), F)[0] if q[0] == "R" else 0.0
            out[f"{st.name}.{q[0]}"] = rows.probes[i] @ u + share
    return out


def test_parse_and_refusals(tmp_path):
    b = BridgeSpec(2, 20.0, 1000.0, 1e9, elements_per_span=10)
    assert [(s.span, s.x, s.support) for s in stn.parse(["span2@0.5", "span1@5m", "support3"], b)] == \
        [(1, 30.01, -1), (0, 5.0, -1), (-1, 40.01, 2)]
    for bad, why in [("span3@0.5", "expected a span from 1 to 2, got 'span3@0.5'"),
                     ("span1@1", "expected a position inside the span (0 < fraction < 1, 0 < metres < 20; a support "
                                 "is \"support{k}\"), got 'span1@1'"),
                     ("support4", "expected a support from 1 to 3, got 'support4'"),
                     ("quarter", 'expected "span{j}@{fraction}", "span{j}@{metres}m" or "support{k}", got \'quarter\'')]:
        with pytest.raises(ValueError) as e:
            stn.parse([bad], b)
        assert str(e.value) == why
    with pytest.raises(ScenarioError) as e:
        load_text('[output]\nstations = ["span1@0.25", "span1@0.25"]\n', tmp_path / "s.toml").to_setup()
    assert "output.stations: expected each station once, got 'span1@0.25' twice" in str(e.value)
    with pytest.raises(ScenarioError) as e:
        load_text('[output]\nstations = "span1@0.25"\n', tmp_path / "s.toml")
    assert "output.stations: expected a list of strings" in str(e.value)


@pytest.mark.parametrize("a", [5.0, 7.5, 12.5])
def test_static_point_load_simply_supported(a):
    """M = P a b / L under the load (a station at a node), R = P b / L and P a / L; a load inside the first
    element, off every node, still gives the exact reactions (the load's direct share at the support)."""
    b = BridgeSpec(1, 25.0, M, EI, elements_per_span=10 if a != 12.5 else 20)
    r = static(b, [f"span1@{a}m", "support1", "support2"], [(a, P)])
    assert r[f"span1@{a}m.M"] == pytest.approx(P * a * (25.0 - a) / 25.0, rel=1e-9)
    assert r["support1.R"] == pytest.approx(P * (25.0 - a) / 25.0, rel=1e-9)
    assert r["support2.R"] == pytest.approx(P * a / 25.0, rel=1e-9)
    r = static(b, ["support1", "support2"], [(0.7, P)])
    assert (r["support1.R"], r["support2.R"]) == pytest.approx((P * 24.3 / 25.0, P * 0.7 / 25.0), rel=1e-9)


def test_two_span_continuous_support_moment():
    """Two equal continuous spans, P at the middle of the first: M_B = -3 P L / 32 over the middle support,
    reactions 13/32, 22/32 and -3/32 P (textbook); the self-weight shares 3/8, 10/8, 3/8 q L."""
    b = BridgeSpec(2, L, M, EI, elements_per_span=10, continuous=True)
    r = static(b, ["support1", "support2", "support3"], [(L / 2, P)])
    assert r["support2.M"] == pytest.approx(-3 * P * L / 32, rel=1e-9)
    assert [r[f"support{k}.R"] for k in (1, 2, 3)] == pytest.approx([13 * P / 32, 22 * P / 32, -3 * P / 32], rel=1e-9)
    assert stn.dead_load_reactions(b) / (M * 9.81 * L) == pytest.approx([3 / 8, 10 / 8, 3 / 8], rel=1e-9)


@pytest.fixture(scope="module")
def crawl():
    """A force crawling at 5 km/h over a damped span (full FE, 20 elements), with and without stations."""
    s0 = replace(setup(ne=20, speed_kmh=5.0, dt=2e-3, damping_ratio=0.02), options=FULL_FE)
    s1 = replace(s0, stations=stn.parse(["span1@0.25", "support1", "support2"], s0.bridge))
    return s1, simulate(make_engine("handcoded", s0)), simulate(make_engine("handcoded", s1))


def test_default_output_unchanged(crawl):
    s1, r0, r1 = crawl
    assert r0.names == [n for n in r1.names if "@" not in n and not n.startswith("support")]
    assert all(np.array_equal(r0[n], r1[n]) for n in r0.names)  # bit for bit
    assert "stations" not in r0.summary and set(r1.summary["stations"]) == {"span1@0.25", "support1", "support2"}


def test_moving_force_influence_lines(crawl):
    """Quasi-statically M(t) at quarter span is P times its influence line x (L - a) / L, a (L - x) / L, within
    the FE's moment error for a load inside the station's element (h / (6 a) = 2.1 % here; measured 2.0 %), and
    the reactions P (L - x) / L, P x / L: the force arriving on the span sets the FE modes above 30 Hz ringing in
    the reaction (2.4 % of P at 0.05 s, 0.5 % at 1 s, 0.2 % at 2 s: the reaction reads the shear, where high modes
    weigh far more than in a deflection); low-passed at 30 Hz it is within 0.5 % throughout."""
    s1, _, r = crawl
    x = s1.law.position(r.t)
    on = (x >= 0) & (x <= L)
    a = L / 4
    il = P * np.where(x <= a, x * (L - a) / L, a * (L - x) / L) * on
    assert np.max(np.abs(r["span1@0.25.M"] - il)) / il.max() < 0.021
    R1, R2 = (lowpass(r[f"support{k}.R"], s1.dt) for k in (1, 2))
    assert np.max(np.abs(R1 - P * (L - x) / L * on)) / P < 0.005  # measured 0.43 %
    assert np.max(np.abs(R2 - P * x / L * on)) / P < 0.005
    assert np.max(np.abs(r["support1.R"] - P * (L - x) / L * on)[r.t > 2.0]) / P < 0.003  # raw: 0.20 % after 2 s
    assert r.summary["stations"]["support1"]["R_dead_load"] == pytest.approx(M * 9.81 * L / 2)


def test_moment_mesh_check_is_measured():
    """The FE moment's static influence line converges as h (the load inside the station's elements; measured
    at quarter span 1.97, 0.99, 0.49 % at 20, 40, 80 elements), the reaction's is exact on any mesh: the check
    measures it against a mesh 4x finer and names the mesh that reaches the tolerance."""
    def err(ne, st=stn.Station("q", 0, L / 4)):
        return stn.mesh_error(BridgeSpec(1, L, M, EI, elements_per_span=ne), st)

    errs = [err(ne) for ne in (20, 40, 80)]
    assert (np.log2(errs[0] / errs[1]), np.log2(errs[1] / errs[2])) == pytest.approx((1.0, 1.0), abs=0.05)
    assert err(10, stn.Station("support1", -1, 0.0, 0)) < 1e-9
    s = setup(ne=10)
    s = replace(s, stations=stn.parse(["span1@0.25", "support1"], s.bridge))
    assert stn.mesh_warnings(s) == [
        f"output.stations: span1@0.25's moment is {err(10):.2g} % off its converged static influence line on this "
        "bridge model (10 elements per span); measured: 20 elements per span reach 2 %"]
    assert stn.mesh_warnings(replace(s, bridge=replace(s.bridge, elements_per_span=20))) == []


def test_engines_agree_on_a_continuous_bridge():
    """Hand-coded (full FE) and Exudyn (ANCF, constraint forces for the reactions) on two continuous spans: moments
    and the middle support's reaction within 0.5 % (RMSD over the run; measured 0.02-0.09 %), displacements
    within 0.1 % (0.009 %); the entry support's reaction, where the arriving wheel rings the hand-coded
    engine's top modes (5 % RMSD raw), within 0.5 % low-passed at 30 Hz."""
    pytest.importorskip("exudyn")
    s = setup(model="sdof", spans=2, ne=10, speed_kmh=100.0, dt=2e-3, damping_ratio=0.02, continuous=True)
    s = replace(s, t_end=0.9, options=FULL_FE, stations=stn.parse(["span1@0.25", "support1", "support2"], s.bridge))
    a, b = simulate(make_engine("handcoded", s)), simulate(make_engine("exudyn", s))

    def rmsd(n, skip=0):
        return np.sqrt(np.mean((a[n][skip:] - b[n][skip:]) ** 2)) / np.sqrt(np.mean(a[n][skip:] ** 2))

    assert rmsd("span1@0.25.disp") < 1e-3
    assert rmsd("span1@0.25.M") < 5e-3 and rmsd("support2.M") < 5e-3 and rmsd("support2.R") < 5e-3
    R1 = [lowpass(r["support1.R"], s.dt) for r in (a, b)]  # the force's arrival rings in the hand-coded engine's
    assert np.sqrt(np.mean((R1[0] - R1[1]) ** 2) / np.mean(R1[0] ** 2)) < 5e-3  # top modes (Exudyn's alpha damps)
    assert a["support1.R"][0] == pytest.approx(b["support1.R"][0], rel=1e-12)  # at rest: the contact's direct share, in both


def test_scenario_run_reports_and_verifies_the_stations(tmp_path):
    """Through the API: the channels in the Result and timeseries.csv, the summary's "stations" block, the
    verification comparing them, the measured mesh check's warning; an empty list is the default (the
    scenario's digest unchanged)."""
    import vbcs_mb.api as api

    text = '[vehicle]\nmodel = "moving_force"\n[bridge]\nelements_per_span = 10\n[run]\nt_end = 0.5\n'
    plain = load_text(text, tmp_path / "s.toml")
    assert load_text(text + '[output]\nstations = []\n', tmp_path / "s.toml").digest() == plain.digest()
    sc = load_text(text + '[output]\nstations = ["span1@0.5", "support2"]\n', tmp_path / "s.toml")
    assert sc.digest() != plain.digest()
    r = api.run(sc, out=tmp_path / "out")
    assert [n for n in r.names if n.startswith(("span1@", "support"))] == \
        ["span1@0.5.disp", "span1@0.5.vel", "span1@0.5.acc", "span1@0.5.M", "support2.R"]
    assert np.array_equal(r["span1@0.5.disp"], r["span1.mid.disp"])
    header = (tmp_path / "out" / "timeseries.csv").read_text().splitlines()[0]
    assert "span1@0.5.M" in header and "support2.R" in header
    assert set(r.summary["stations"]["span1@0.5"]) == {"disp_min", "disp_max", "acc_peak", "acc_30hz_peak", "M_max",
                                                       "M_min"}
    assert {"span1@0.5.M", "span1@0.5.acc_30hz", "support2.R_30hz"} <= set(r.verification["channels"])
    assert set(r.summary["stations"]["support2"]) == {"R_30hz_max", "R_30hz_min", "R_dead_load"}
    assert len(r.verification["steps"]) > 1  # reported from a finer run: its 30 Hz bands filtered on its own grid
    assert r.summary["stations"]["span1@0.5"]["acc_30hz_peak"] == r.summary["deck_acceleration_30hz"]["span1"]
    assert [w for w in r.warnings if w.startswith("output.stations:")] == [  # 10 elements: the moment, measured
        "output.stations: span1@0.5's moment is 3 % off its converged static influence line on this bridge model "
        "(10 elements per span); measured: 20 elements per span reach 2 %"]


def test_modal_basis_recovers_moment_and_reaction():
    """With the default modal cut-off (3 modes below 43 Hz here) moments and reactions come by the mode-acceleration
    method: against the full FE (every DOF) within 0.3 % RMSD (measured 0.04-0.1 % at 40 elements, 0.25 ms),
    where the modes alone (13 % off the static moment, 86 % off the reaction) could not be."""
    s = setup(ne=20, speed_kmh=100.0, dt=5e-4, damping_ratio=0.02)
    s = replace(s, stations=stn.parse(["span1@0.25", "support1", "support2"], s.bridge))
    modal = simulate(make_engine("handcoded", s))
    assert make_engine("handcoded", s).basis.n == 3
    full = simulate(make_engine("handcoded", replace(s, options=FULL_FE)))

    def rmsd(n, f=lambda x: x):
        a, b = f(modal[n]), f(full[n])
        return np.sqrt(np.mean((a - b) ** 2) / np.mean(b ** 2))

    assert rmsd("span1@0.25.M") < 3e-3
    for n in ("support1.R", "support2.R"):  # the full FE's top modes ring at the arrival: compared at 30 Hz
        assert rmsd(n, lambda x: lowpass(x, s.dt)) < 3e-3


def test_docs_example_runs(capsys, monkeypatch):
    """docs/stations.md's example prints what the page says (Case 1, verified; run in this process)."""
    import re

    from conftest import ROOT

    text = (ROOT / "docs/stations.md").read_text()
    code = re.search(r"<!-- stations-example[^>]*-->\s*```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(ROOT)
    exec(compile(code, "docs/stations.md", "exec"), {})
    first, second = capsys.readouterr().out.splitlines()[:2]
    assert f"prints `{first}` and `{second}`" in " ".join(text.split())


@settings(max_examples=int(os.environ.get("VBCS_HYPOTHESIS_EXAMPLES", "40")), deadline=None)
@given(xi=st_.floats(0.01, 0.99), ne=st_.integers(4, 24), node=st_.integers(1, 23))
def test_static_recovery_is_exact_wherever_the_load(xi, ne, node):
    """Over the load's position and the mesh: on two equal continuous spans the reactions are the textbook
    R_A = P (1 - xi) + M_B / L, R_C = M_B / L, R_B = P - R_A - R_C with M_B = -P L xi (1 - xi^2) / 4 (load at
    xi L in span 1), for any load inside any element (Hermite FE: nodal values exact, the load's consistent
    share); M_B over the support and the moment at an interior node of span 1 are exact while the load is not
    in an element next to them (then the FE moment is linear where the beam's is)."""
    b = BridgeSpec(2, L, M, EI, elements_per_span=ne, continuous=True)
    h, a = L / ne, xi * L
    node = 1 + node % (ne - 1)
    MB = -P * L * xi * (1 - xi**2) / 4
    RA, RC = P * (1 - xi) + MB / L, MB / L
    r = static(b, ["support1", "support2", "support3", f"span1@{node * h}m"], [(a, P)])
    assert [r["support1.R"], r["support2.R"], r["support3.R"]] == pytest.approx([RA, P - RA - RC, RC], rel=1e-7,
                                                                                abs=1e-7 * P)
    if a < L - h:
        assert r["support2.M"] == pytest.approx(MB, rel=1e-7, abs=1e-7 * P * L)
    x = node * h
    if abs(a - x) > h:
        exact = RA * x - P * max(x - a, 0.0)  # statics of span 1 from its left end
        assert r[f"span1@{x}m.M"] == pytest.approx(exact, rel=1e-7, abs=1e-7 * P * L)


def test_the_sweeps_fast_path_refuses_stations(tmp_path, capsys):
    """The fast path computes the midspans' summary numbers only: stations asked of it are refused, not dropped."""
    from conftest import ROOT

    from vbcs_mb import cli

    hslm = ROOT / "scenarios" / "hslm_a1.toml"
    rc = cli.main(["sweep", str(hslm), "--param", "run.speed_kmh", "--values", "200,210", "--fast", "--out",
                   str(tmp_path / "s"), "--quiet", "--set", 'output.stations=["span1@0.25"]'])
    assert rc == 2 and not (tmp_path / "s").exists()
    assert capsys.readouterr().err == (f"vbcs: error: {hslm}: output.stations: the fast path reports the midspans "
                                       "only; use the general engine: vbcs sweep without --fast\n")

