"""Compensation designed on the identified plant: band, taps and notches, by a rule, checked by the loop.

The band-limited compensator commands u = H x, H = 1 + Q F N (:mod:`.bandlimit`: F the low-pass at
3 x the band, N the notches, Q 3 taps). Designed on the identified plant G (the mean of the
actuators' own displacement channels, :meth:`~.ident.plant.IdentifiedPlant.own`) and the target
the test will ask for (:func:`target_spectrum`: the roughness under the specimen's first actuator
plus the bridge's quasi-static deflection under the vehicle's weight, sampled over the crossing):

1. **Notches** at the plant's lightly damped modes above the band (damping below ``NOTCH_DAMPING``,
   one per frequency, quality factor ``NOTCH_Q``): the correction does not excite them.
2. **Taps** fitted so that 1 + Q F N is the identified plant's inverse 1 / G over 0..band
   (:func:`~.bandlimit.fit_taps`, exact at DC): the model-based inverse of the loaded actuator,
   not of Eq. 15. The predicted tracking error J2 (the benchmark's NRMS error,
   sqrt(sum W |H G - 1|^2 / sum W)) is reported beside the uncompensated one's; ``fit_tracking``
   minimises it instead (studied in docs/actuator-csi.md, not the default: it costs the
   structure's accuracy).
3. **Band**: the widest of ``CANDIDATES`` whose command gain ||h||_1 stays within ``H1_MAX``
   (the command's peak rate and acceleration over the target's: docs/actuators.md) and whose
   loop check passes (:func:`~.loopcheck.amplification` within the limit, at the nominal plant).
   If none passes, no compensation.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from .bandlimit import TAPS, band_lowpass, fit_taps, frequency_response, peak_gain

__all__ = ["CANDIDATES", "Design", "target_spectrum", "fit_tracking", "notches_for", "design"]

CANDIDATES = (2.0, 3.0, 4.0, 5.0, 6.0)  # Hz: 6 Hz is the most accurate on Eq. 15 (docs/actuators.md)
NOTCH_Q, NOTCH_DAMPING = 3.0, 0.1
H1_MAX = 6.0  # the command's peak rate and acceleration at most this x the target's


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

    def as_dict(self) -> dict:
        return {"band_hz": self.band, "notches": [list(n) for n in self.notches], "taps": self.weights.tolist(),
                "predicted_J2": self.j2, "predicted_J2_none": self.j2_none, "h1": self.gain,
                "loop_amplification": self.amplification, "candidates": self.table}


def target_spectrum(setup, sub, every=5):
    """(f Hz, W): the power spectrum of the first vertical actuator's predicted target over the
    crossing: the mean roughness under its contacts plus the bridge's quasi-static deflection
    there under every contact's static load (sampled every ``every`` steps, linear in between)."""
    xs, vs, b = sub.xs, sub.vs, sub.basis
    a = int(sub.vert[0])
    mine = xs.contacts[np.asarray(xs.actuators[a].contacts, dtype=int)]
    dt = setup.dt
    t = np.arange(0.0, setup.t_end, dt)
    x = vs.contact_x[mine][None, :] + setup.speed * t[:, None]
    r = np.asarray(setup.profile(x.ravel()), dtype=float).reshape(x.shape).mean(axis=1)
    ts = t[::every]
    Kinv = np.linalg.pinv(b.K)
    loads = vs.static_loads.copy()
    own = sub.setup.vehicle.without_car(xs.car)[1]
    from ..vehicle.matrices import vehicle_system

    loads[xs.contacts] = vehicle_system(own).static_loads  # the specimen's weight reaches the bridge too
    w = np.array([(b.operator(vs.contact_x[mine] + setup.speed * ti).mean(axis=0) @ Kinv
                   @ (b.operator(vs.contact_x + setup.speed * ti).T @ -loads)) for ti in ts])
    target = r + np.interp(t, ts, w)
    target = target - target.mean()
    n = 8 * t.size  # zero-padded: lines every 1 / (8 t_end), finer than the plant's modes are wide
    return np.fft.rfftfreq(n, dt), np.abs(np.fft.rfft(target, n)) ** 2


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


def design(plant, setup, sub, loop, candidates=CANDIDATES, log=None) -> Design:
    """The design rule (module doc). ``loop(H)`` -> the loop check's amplification exponent and
    whether it passes, for a compensator (``None``: no compensation)."""
    from .bandlimit import BandLimited

    dt = setup.dt
    f, W = target_spectrum(setup, sub)
    f, W = f[1:], W[1:]  # the mean is removed: DC carries nothing (and an integrator's pole sits there)
    G = plant.own(f)
    none = float(np.sqrt(np.sum(W * np.abs(G - 1) ** 2) / np.sum(W))) * 100
    rows = []
    for band in candidates:
        if not 3.0 * band < 0.5 / dt:
            continue
        notches = notches_for(plant, band, dt)
        sos = band_lowpass(band, dt, notches=notches).sos
        q = fit_taps(lambda x: 1.0 / plant.own(x), band, dt, sos, TAPS)
        H = frequency_response(sos, q, f, dt)
        j2 = float(np.sqrt(np.sum(W * np.abs(H * G - 1) ** 2) / np.sum(W))) * 100
        rows.append({"band_hz": band, "notches": [list(n) for n in notches], "taps": q.tolist(),
                     "predicted_J2": j2, "h1": peak_gain(sos, q), "loop_amplification": None, "accepted": False})
    best = None
    for row in sorted(rows, key=lambda r: -r["band_hz"]):  # the widest band first: the first that passes wins
        if row["h1"] > H1_MAX:
            continue
        notches, q = tuple(tuple(n) for n in row["notches"]), np.array(row["taps"])
        amp, ok = loop(BandLimited(None, dt, row["band_hz"], notches=notches, weights=q))
        row["loop_amplification"], row["accepted"] = amp, bool(ok)
        if log:
            log(f"design: band {row['band_hz']:g} Hz, notches at {[n[0] for n in notches]} Hz: predicted J2 "
                f"{row['predicted_J2']:.1f} % (none {none:.1f} %), ||h||_1 {row['h1']:.2f}, loop amplification "
                f"{np.exp(amp):.3g}{'' if ok else ' (rejected)'}")
        if ok:
            best = Design(row["band_hz"], notches, q, row["predicted_J2"], none, row["h1"], amp)
            break
    if best is None:
        amp, _ = loop(None)
        best = Design(0.0, (), np.zeros(1), none, none, 1.0, amp)
    best.table = rows
    return best
