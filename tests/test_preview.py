"""The track's preview (hybrid/preview.py) and the design rule that chooses it (hybrid/design.py): the
roughness is compensated ahead of time above the compensator's band, never tracking worse than none."""

import doctest
import json

import numpy as np
from conftest import ROOT
from hypothesis import given, settings, strategies as st

from vbcs_mb.hybrid import design as design_module
from vbcs_mb.hybrid import preview
from vbcs_mb.scenario.loader import load

CASE1 = ROOT / "scenarios/case1.toml"
QUICK = ['hybrid.actuator="servo_hydraulic"', "hybrid.identify_period=0.5", "run.t_end=0.45"]


def test_doctests_pass():
    assert doctest.testmod(preview).failed == 0


def eq15(f, xi=1.5, w=210.0, tau=5e-4):
    s = 2j * np.pi * np.asarray(f)
    return w**2 * np.exp(-s * tau) / (s * s + 2 * xi * w * s + w**2)


@settings(max_examples=40, deadline=None)
@given(band=st.floats(1.0, 10.0), f_stop=st.floats(10.0, 100.0), lead=st.floats(0.0, 0.03))
def test_the_roughness_never_tracks_worse_than_with_the_causal_compensator(band, f_stop, lead):
    """H_r G - 1 = (1 - S L)(H G - 1) at every frequency, whatever H is (here a lead e^(s lead) that
    overshoots above its band, as a causal compensator's correction does): 0 from 2 B to f_stop / 2, and
    H_r = H inside the band and above f_stop (the preview adds nothing there)."""
    f = np.linspace(0.0, 200.0, 2001)
    G, H = eq15(f), np.exp(2j * np.pi * f * lead) * (1.0 + (f > band))
    H_r = preview.response(G, f, f_stop, H, band)
    SL = preview.taper(f, f_stop) * (1.0 - preview.taper(f, 2 * band))
    assert np.allclose(H_r * G - 1, (1 - SL) * (H * G - 1), atol=1e-12)
    assert np.all(np.abs(H_r * G - 1) <= np.abs(H * G - 1) + 1e-12)
    exact = (f >= 2 * band) & (f <= f_stop / 2)
    assert np.allclose((H_r * G)[exact], 1.0, atol=1e-12)
    outside = (f <= band) | (f >= f_stop)
    assert np.array_equal(H_r[outside], H[outside])


def test_the_corrections_are_the_filter_on_the_series_exactly():
    """c = (H_r - H) r by FFT over a padded series: for H_r - H = z^m - 1 (m steps ahead) it is
    r_{k+m} - r_k, the pads dropped, to rounding."""
    dt, m, pad = 1e-3, 7, 200
    k = np.arange(1200)
    r = np.column_stack([np.sin(0.013 * k) + 0.1 * np.cos(0.31 * k), 1e-3 * k])
    c = preview.corrections(r, lambda f: np.exp(2j * np.pi * f * m * dt), lambda f: np.ones_like(f), dt, pad)
    assert c.shape == (1200 - 2 * pad, 2)
    assert np.allclose(c, r[pad + m: 1200 - pad + m] - r[pad: 1200 - pad], atol=1e-9)


def test_a_target_that_does_not_move_has_no_predicted_j2(monkeypatch):
    """A specimen that never reaches the bridge of a smooth track asks for nothing: J2 is undefined there
    (its normalisation is the target's spread), reported as None, not NaN (it divided by zero), no preview
    is designed, and the band is chosen by the rest of the rule."""
    from vbcs_mb.hybrid.config import HybridConfig
    from vbcs_mb.hybrid.experiment import experimental_setup, virtual_lab
    from vbcs_mb.hybrid.ident.model import servo_model

    G = eq15(np.linspace(0.1, 100.0, 50))
    zero = np.zeros_like(G)
    assert design_module.predicted_j2(G, zero, zero, np.ones_like(G)) is None
    sc = load(CASE1, ['hybrid.actuator="servo_hydraulic"'])
    setup, cfg = sc.to_setup(), HybridConfig.from_scenario(sc)
    plant = servo_model(virtual_lab(setup, cfg, experimental_setup(setup, cfg, sc.path)).plant)
    f = np.fft.rfftfreq(2000, setup.dt)
    monkeypatch.setattr(design_module, "target_parts", lambda setup, sub: (f, 0 * f + 0j, 0 * f + 0j))
    with np.errstate(all="raise"):
        d = design_module.design(plant, setup, None, lambda comp: (0.0, True))
    assert d.band == 6.0 and d.j2 is None and d.j2_none is None and d.preview == 0.0
    json.dumps(d.as_dict(), allow_nan=False)


def hybrid(sets):
    from vbcs_mb import api

    return api.hybrid(load(CASE1, QUICK + sets)).summary


def test_on_a_short_case1_the_designed_loop_tracks_better_than_none():
    """The default (identify, design with the preview, check) against no compensation on 0.45 s of Case 1
    under the servo-hydraulic actuator: the design's J2 is below none's, as predicted, and the structure
    as accurate as without the preview (the full Case 1: J2 11.5 % against 35.5 %, docs/actuator-csi.md)."""
    designed = hybrid(['hybrid.loop_check="nominal"'])
    none = hybrid(['hybrid.compensation="none"', 'hybrid.plant_file=""'])  # the same loop, nothing identified
    d = designed["hybrid"]["design"]
    assert d["band_hz"] == 6.0 and d["preview_hz"] > 0
    assert d["predicted_J2_preview"] < d["predicted_J2_none"] < d["predicted_J2"]  # the bump above the band
    j2, j2_none = designed["criteria"]["actuators"]["act1"]["J2"], none["criteria"]["actuators"]["act1"]["J2"]
    assert j2 < 0.5 * j2_none
    assert designed["metrics"]["span1.mid.disp"]["rmsd"] < none["metrics"]["span1.mid.disp"]["rmsd"]
    json.dumps(d, allow_nan=False)  # every predicted number is a number
