"""Compensation designed on the identified plant: band, taps and notches, by a rule, checked by the loop.

The band-limited compensator commands u = H x, H = 1 + Q F N (:mod:`.bandlimit`: F the low-pass at
3 x the band, N the notches, Q 3 taps). Designed on the identified plant G (the mean of the
actuators' own displacement channels, :meth:`~.ident.plant.IdentifiedPlant.own`) and the target
the test will ask for (:func:`target_parts`: the roughness under the specimen's first actuator
plus the bridge's quasi-static deflection under the vehicle's weight, sampled over the crossing):

1. **Notches** at the plant's lightly damped modes above the band (damping below ``NOTCH_DAMPING``,
   one per frequency, quality factor ``NOTCH_Q``): the correction does not excite them.
2. **Taps** fitted so that 1 + Q F N is the identified plant's inverse 1 / G over 0..band
   (:func:`~.bandlimit.fit_taps`, exact at DC): the model-based inverse of the loaded actuator,
   not of Eq. 15. The predicted tracking error J2 (:func:`predicted_j2`, the benchmark's NRMS
   error) is reported beside the uncompensated one's; ``fit_tracking`` minimises it instead
   (studied in docs/actuator-csi.md, not used: it costs the structure's accuracy).
3. **Band**: the widest of ``CANDIDATES`` whose command gain ||h||_1 stays within ``H1_MAX``
   (the command's peak rate and acceleration over the target's: docs/actuators.md) and whose
   loop check passes (:func:`~.loopcheck.amplification` within the limit, at the nominal plant).
   If none passes, no compensation.
4. **Preview** of the roughness (:mod:`.preview`, with a band): of ``PREVIEW_CANDIDATES`` up to the
   identified band and below the first notched mode, the f_stop with the lowest predicted J2
   whose ||h_r||_1 stays within ``H1_MAX``, if it predicts better tracking than without
   (:func:`preview_for`). Above the band the causal H must overshoot (Bode), which made Case 1
   track worse than no compensation; the preview inverts the known roughness there instead.

A target that does not move (a smooth track the specimen never reaches the bridge of) has no
J2: every prediction is then None and the band is chosen by steps 1-3 alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from .bandlimit import TAPS, band_lowpass, fit_taps, frequency_response, peak_gain

__all__ = ["CANDIDATES", "PREVIEW_CANDIDATES", "Design", "target_parts", "target_spectrum", "predicted_j2",
           "fit_tracking", "notches_for", "preview_for", "design"]

CANDIDATES = (2.0, 3.0, 4.0, 5.0, 6.0)  # Hz: 6 Hz is the most accurate on Eq. 15 (docs/actuators.md)
NOTCH_Q, NOTCH_DAMPING = 3.0, 0.1
H1_MAX = 6.0  # the command's peak rate and acceleration at most this x the target's
PREVIEW_CANDIDATES = (10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0)  # Hz: f_stop of the roughness' preview


@dataclass
class Design:
    band: float  # Hz; 0: no compensation
    notches: tuple  # ((f0 Hz, Q), ...)
    weights: np.ndarray  # Q's taps
    j2: float  # predicted NRMS tracking error (%)
    j2_none: float
    gain: float  # ||h||_1
    amplification: float  # the loop check's, nominal
    table: list = field(default_factory=list)  # every candidate: band, j2, gain, amplification, accepted
    preview: float = 0.0  # Hz: f_stop of the roughness' preview (:mod:`.preview`); 0: none
    j2_preview: float | None = None  # predicted J2 (%) with the preview
    preview_table: list = field(default_factory=list)  # every f_stop tried: predicted J2, ||h_r||_1, accepted

    def as_dict(self) -> dict:
        return {"band_hz": self.band, "notches": [list(n) for n in self.notches], "taps": self.weights.tolist(),
                "predicted_J2": self.j2, "predicted_J2_none": self.j2_none, "h1": self.gain,
                "loop_amplification": self.amplification, "candidates": self.table,
                "preview_hz": self.preview, "predicted_J2_preview": self.j2_preview,
                "preview_candidates": self.preview_table}


def target_parts(setup, sub, every=5):
    """(f Hz, R, D): the spectra (complex, zero-padded rfft) of the first vertical actuator's predicted
    target over the crossing, its two parts: R the mean roughness under its contacts (known ahead:
    :mod:`.preview`), D the bridge's quasi-static deflection there under every contact's static load
    (sampled every ``every`` steps, linear in between), each without its mean."""
    from .preview import track_under

    xs, vs, b = sub.xs, sub.vs, sub.basis
    a = int(sub.vert[0])
    mine = xs.contacts[np.asarray(xs.actuators[a].contacts, dtype=int)]
    dt = setup.dt
    t = np.arange(0.0, setup.t_end, dt)
    r = track_under(setup, xs, vs, t)[:, a]
    ts = t[::every]
    Kinv = np.linalg.pinv(b.K)
    loads = vs.static_loads.copy()
    own = sub.setup.vehicle.without_car(xs.car)[1]
    from ..vehicle.matrices import vehicle_system

    loads[xs.contacts] = vehicle_system(own).static_loads  # the specimen's weight reaches the bridge too
    w = np.array([(b.operator(vs.contact_x[mine] + setup.speed * ti).mean(axis=0) @ Kinv
                   @ (b.operator(vs.contact_x + setup.speed * ti).T @ -loads)) for ti in ts])
    w = np.interp(t, ts, w)
    n = 8 * t.size  # zero-padded: lines every 1 / (8 t_end), finer than the plant's modes are wide
    return np.fft.rfftfreq(n, dt), np.fft.rfft(r - r.mean(), n), np.fft.rfft(w - w.mean(), n)


def target_spectrum(setup, sub, every=5):
    """(f Hz, W): the power spectrum |R + D|^2 of the first vertical actuator's predicted target over the
    crossing (:func:`target_parts`)."""
    f, R, D = target_parts(setup, sub, every)
    return f, np.abs(R + D) ** 2


def predicted_j2(G, R, D, H, H_r=None) -> float | None:
    """The predicted tracking error J2 (%): the benchmark's NRMS error of the measured displacement
    against the target, 100 sqrt(sum |(H G - 1) D + (H_r G - 1) R|^2 / sum |R + D|^2) over the target's
    lines (H on the whole target, H_r on its roughness: :mod:`.preview`; H_r = H without preview). None
    when the target does not move (J2 is undefined: a specimen that never reaches the bridge of a
    smooth track)."""
    H_r = H if H_r is None else H_r
    total = float(np.sum(np.abs(R + D) ** 2))
    if not total > 0:
        return None
    return float(np.sqrt(np.sum(np.abs((H * G - 1) * D + (H_r * G - 1) * R) ** 2) / total)) * 100


def fit_tracking(G, W, f, sos, dt, taps=TAPS, dc=None) -> np.ndarray:
    """Taps q minimising sum W |(1 + Q F) G - 1|^2 with Q(0) = 1 / G(0) - 1 (``dc``; module doc, step 2).

    >>> dt = 1e-3; f = np.linspace(0.0, 200.0, 801); s = 2j * np.pi * f
    >>> G = 210.0**2 / (s * s + 2 * 1.5 * 210.0 * s + 210.0**2)        # Eq. 15 with tau = dt / 2
    >>> sos = signal.butter(3, 18.0, fs=1 / dt, output="sos")
    >>> q = fit_tracking(G, 1.0 / (1.0 + f**2), f, sos, dt)            # a target falling as 1/f^2
    >>> bool(abs(q.sum()) < 1e-12)                                       # exact at DC
    True
    >>> H = frequency_response(sos, q, f, dt)
    >>> bool(np.sum(np.abs(H * G - 1) ** 2 / (1 + f**2)) < np.sum(np.abs(G - 1) ** 2 / (1 + f**2)))
    True
    """
    _, F = signal.sosfreqz(sos, worN=f, fs=1.0 / dt)
    c = float(np.real(1.0 / G[0]) - 1.0) if dc is None else float(dc)
    E = np.exp(-1j * np.outer(2 * np.pi * f * dt, np.arange(int(taps))))
    A = (G * F)[:, None] * (E[:, 1:] - E[:, :1])  # q_0 = c - sum_{k>=1} q_k
    b = 1.0 - G - c * G * F
    w = np.sqrt(np.asarray(W, dtype=float))
    A, b = A * w[:, None], b * w
    q = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([b.real, b.imag]), rcond=None)[0]
    return np.concatenate([[c - q.sum()], q])


def notches_for(plant, band, dt, q=NOTCH_Q, damping=NOTCH_DAMPING) -> tuple:
    """(f0, Q) for each lightly damped identified mode above ``band`` and within the identified band
    (the excitation's highest line; a mode beyond it is the fit's extrapolation), once per 2 %."""
    top = min(float(plant.excitation.get("f_max_hz", 0.45 / dt)), 0.45 / dt)
    out = []
    for m in sorted(plant.lightly_damped(band, top, damping), key=lambda m: m["hz"]):
        if not out or m["hz"] > 1.02 * out[-1][0]:
            out.append((round(m["hz"], 3), q))
    return tuple(out)


def preview_for(plant, band, notches, G, f, R, D, Hf, dt, candidates=PREVIEW_CANDIDATES) -> tuple:
    """(f_stop Hz or 0, its predicted J2, the rows): step 4 of the module doc. ``Hf(f)``: the chosen
    compensator's response (of ``band`` Hz, > 0); ``notches``: its notches (a lightly damped mode above
    the band caps f_stop: the own channel G inverted there is not what the coupled actuators do)."""
    from . import preview

    H = Hf(f)
    top = min(float(plant.excitation.get("f_max_hz", 0.45 / dt)), 0.45 / dt)
    if notches:
        top = min(top, min(n[0] for n in notches))
    without = predicted_j2(G, R, D, H)
    rows, best = [], (0.0, without)
    for f_stop in candidates:
        if f_stop > top:
            continue
        j2 = predicted_j2(G, R, D, H, preview.response(G, f, f_stop, H, band))
        h1 = preview.peak_gain(plant, f_stop, Hf, band, dt)
        ok = h1 <= H1_MAX and j2 is not None and without is not None and j2 < best[1]
        rows.append({"f_stop_hz": f_stop, "predicted_J2": j2, "h1": h1, "accepted": False})
        if ok:
            best = (f_stop, j2)
    for row in rows:
        row["accepted"] = row["f_stop_hz"] == best[0]
    return best[0], best[1], rows


def design(plant, setup, sub, loop, candidates=CANDIDATES, log=None) -> Design:
    """The design rule (module doc). ``loop(H)`` -> the loop check's amplification exponent and
    whether it passes, for a compensator (``None``: no compensation)."""
    from .bandlimit import BandLimited

    dt = setup.dt
    f, R, D = target_parts(setup, sub)
    f, R, D = f[1:], R[1:], D[1:]  # the mean is removed: DC carries nothing (and an integrator's pole sits there)
    G = plant.own(f)
    none = predicted_j2(G, R, D, np.ones_like(G))
    rows = []
    for band in candidates:
        if not 3.0 * band < 0.5 / dt:
            continue
        notches = notches_for(plant, band, dt)
        sos = band_lowpass(band, dt, notches=notches).sos
        q = fit_taps(lambda x: 1.0 / plant.own(x), band, dt, sos, TAPS)
        rows.append({"band_hz": band, "notches": [list(n) for n in notches], "taps": q.tolist(),
                     "predicted_J2": predicted_j2(G, R, D, frequency_response(sos, q, f, dt)),
                     "h1": peak_gain(sos, q), "loop_amplification": None, "accepted": False})
    best = None
    for row in sorted(rows, key=lambda r: -r["band_hz"]):  # the widest band first: the first that passes wins
        if row["h1"] > H1_MAX:
            continue
        notches, q = tuple(tuple(n) for n in row["notches"]), np.array(row["taps"])
        amp, ok = loop(BandLimited(None, dt, row["band_hz"], notches=notches, weights=q))
        row["loop_amplification"], row["accepted"] = amp, bool(ok)
        if log:
            log(f"design: band {row['band_hz']:g} Hz, notches at {[n[0] for n in notches]} Hz: predicted J2 "
                f"{_pct(row['predicted_J2'])} (none {_pct(none)}), ||h||_1 {row['h1']:.2f}, loop amplification "
                f"{np.exp(amp):.3g}{'' if ok else ' (rejected)'}")
        if ok:
            best = Design(row["band_hz"], notches, q, row["predicted_J2"], none, row["h1"], amp)
            break
    if best is None:
        amp, _ = loop(None)
        best = Design(0.0, (), np.zeros(1), none, none, 1.0, amp)
    best.table = rows
    if best.band > 0:  # the preview takes over above the band (without one it would invert the specimen's modes)
        sos = band_lowpass(best.band, dt, notches=best.notches).sos
        best.preview, best.j2_preview, best.preview_table = preview_for(
            plant, best.band, best.notches, G, f, R, D, lambda x: frequency_response(sos, best.weights, x, dt), dt)
    if log:
        log("design: preview of the track's roughness " + (
            f"up to {best.preview:g} Hz: predicted J2 {_pct(best.j2_preview)} (without {_pct(best.j2)}, none "
            f"{_pct(none)})" if best.preview else "off (no candidate predicts better tracking)"))
    return best


def _pct(v) -> str:
    return "undefined (the target does not move)" if v is None else f"{v:.1f} %"
