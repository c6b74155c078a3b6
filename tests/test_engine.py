"""Hand-coded engine: analytic anchors and agreement with an independent modal solution."""

import numpy as np
import pytest
from conftest import Smooth, defaults, run_engine
from modal_reference import fryba_midspan, solve

from vbcs_mb.bridge.spec import BridgeSpec
from vbcs_mb.engines import make_engine
from vbcs_mb.engines.base import channel_names
from vbcs_mb.metrics import rmsd
from vbcs_mb.roughness import make_profile
from vbcs_mb.setup import Setup

CASE1 = dict(span_length=25.0, mass_per_length=2303.0, EI=8.323e9)


def setup_for(model, spans=1, speed_kmh=100.0, dt=1e-3, profile=None, integrator="central_difference", **kw):
    p, build = defaults(model)
    p.update(kw.pop("params", {}))
    options = {"handcoded": {"integrator": integrator, "modal_cutoff_hz": kw.pop("cutoff", "auto")}}
    b = BridgeSpec(spans, **CASE1, **kw)
    v = build(p)
    speed = speed_kmh / 3.6
    return Setup(v, b, speed, dt, (b.length + v.length) / speed, profile or Smooth(), options)


def HandcodedEngine(s):  # noqa: N802 - the hand-coded engine with the set-up's own settings
    return make_engine("handcoded", s)


@pytest.mark.parametrize("integrator", ["central_difference", "cr", "newmark"])
def test_fryba_moving_force_peak(integrator):
    # the docs/paper-readings.md anchor: 5750 g at 100 km/h peaks at ~2.397 mm; Fryba's series within 0.5 %
    s = setup_for("moving_force", integrator=integrator)
    r = run_engine(HandcodedEngine(s))
    exact = fryba_midspan(5750 * 9.81, s.speed, s.bridge, r["t"])
    peak, peak_exact = -r["span1.mid.disp"].min(), -exact.min()
    assert peak_exact * 1e3 == pytest.approx(2.397, abs=0.002)
    assert peak == pytest.approx(peak_exact, rel=5e-3)


def test_static_deflection_by_a_slow_crossing():
    # at 1 km/h the dynamic part is ~(v / L f1)^2 small: the peak is P L^3 / 48 EI = 2.206 mm within 0.3 %
    # (full FE model: truncating to the modes a 10 ms step resolves would drop ~1.5 % of the static deflection)
    s = setup_for("moving_force", speed_kmh=1.0, dt=0.01, integrator="cr", cutoff=0.0)
    r = run_engine(HandcodedEngine(s))
    assert -r["span1.mid.disp"].min() * 1e3 == pytest.approx(2.206, rel=3e-3)


def test_yang_yau_sprung_mass():
    # Yang & Yau (1997) via docs/paper-readings.md: the sprung mass peaks at about 2.41 mm
    r = run_engine(HandcodedEngine(setup_for("sdof")))
    assert -r["span1.mid.disp"].min() * 1e3 == pytest.approx(2.41, abs=0.01)


def test_output_channels_follow_the_contract():
    s = setup_for("train", spans=2, params={"cars": 2})
    names = HandcodedEngine(s).channel_names
    assert names == channel_names(s)
    for n in ("span1.mid.disp", "span2.mid.acc", "car1.body.disp", "car1.body.pitch", "car2.bogie4.disp",
              "car2.x", "contact1.disp", "contact32.force"):
        assert n in names
    assert "contact33.disp" not in names


def test_train_crosses_several_spans_and_contact_passes_gaps_smoothly():
    s = setup_for("train", spans=3, speed_kmh=160.0, params={"cars": 2})
    r = run_engine(HandcodedEngine(s))
    for j in (1, 2, 3):
        assert r[f"span{j}.mid.disp"].min() < -5e-3  # every span is loaded by the train
    # the first wheel enters span 2 at t = 25.01 / v: its track point moves continuously (no jump > 0.1 mm)
    w = r["contact1.disp"]
    assert np.max(np.abs(np.diff(w))) < 1e-4
    # vertical impulse balance: the time average of all contact forces is the train's weight (the momentum
    # left at the end, m |v_y| / T, is below 0.5 % of it)
    total = np.mean(sum(r[f"contact{c}.force"] for c in range(1, 33)))
    assert total == pytest.approx(2 * (44600 + 4 * 1200) * 9.81, rel=5e-3)


def test_continuous_bridge_runs_and_is_stiffer():
    # a continuous two-span beam deflects less at midspan than two simply supported spans
    sep = run_engine(HandcodedEngine(setup_for("moving_force", spans=2)))
    con = run_engine(HandcodedEngine(setup_for("moving_force", spans=2, continuous=True, gap=0.0)))
    assert -con["span1.mid.disp"].min() < 0.8 * -sep["span1.mid.disp"].min()


def test_contact_forces_hook_adds_load():
    # a proxy force of -P (lifting the axle) cancels the moving force: the bridge stays at rest
    s = setup_for("moving_force")
    e = HandcodedEngine(s)
    e.set_contact_forces(np.array([-5750 * 9.81]))
    r = run_engine(e)
    assert np.max(np.abs(r["span1.mid.disp"])) < 1e-12


# --- agreement with the independent modal-superposition solution -------------------
def agreement(s, channels):
    r = run_engine(HandcodedEngine(s))
    ref = solve(s.vehicle, s.bridge, s.speed, s.profile, r["t"], modes=40)
    return {ch: rmsd(r[ch], ref[ch]) for ch in channels}


@pytest.mark.heavy
def test_case1_against_modal_reference():
    # issue target: RMSD < 0.5 % midspan displacement, < 1 % car body (paper Case 1 with its roughness)
    s = setup_for("sdof", profile=make_profile("paper", 1))
    err = agreement(s, ["span1.mid.disp", "car1.body.disp"])
    assert err["span1.mid.disp"] < 5e-3 and err["car1.body.disp"] < 1e-2, err


@pytest.mark.heavy
def test_case2_against_modal_reference():
    s = setup_for("train", spans=5, speed_kmh=160.0)
    chans = [f"span{j}.mid.disp" for j in range(1, 6)] + [f"car{k}.body.disp" for k in range(1, 6)]
    err = agreement(s, chans)
    assert max(err[c] for c in chans if "span" in c) < 5e-3, err
    assert max(err[c] for c in chans if "car" in c) < 1e-2, err
