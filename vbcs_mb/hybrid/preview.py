"""The track's preview: the roughness part of the targets, inverted on the identified plant ahead of time.

A vertical actuator's target is the deflection under its contacts plus the track's roughness
there, T = w + r (:meth:`~.rig.ExperimentalSetup.targets`). The loop knows w only as it comes;
r it knows for the whole test before the first command (the profile, the contacts and the motion
law are the scenario's). So the roughness can be compensated without Bode's price: a causal
compensator H that leads in its band B must overshoot above it (:mod:`.bandlimit`), a non-causal
one need not. The command is

    u = H T + phi_k c_k,    c = (H_r - H) r,    H_r = H + S L (1 / G - H),

so H acts on w and, inside its band, on r; between 2 B and f_stop H_r takes over (phi_k:
:func:`~.bandlimit.fade_in` after the start). G is the identified plant's own displacement
channel (:meth:`~.ident.plant.IdentifiedPlant.own`), L a real, zero-phase taper, 1 up to
f_stop / 2, a raised cosine to 0 at f_stop, and S the same taper rising from 0 at B to 1 at 2 B
(:func:`taper`). At every frequency the roughness' tracking error is

    H_r G - 1 = (1 - S L) (H G - 1),    |H_r G - 1| <= |H G - 1|    (0 <= S L <= 1),

never worse than the causal compensator's, 0 where S L = 1 (2 B to f_stop / 2), and unchanged
outside B..f_stop: c has nothing there, so the preview does not excite the loaded plant's
modes above f_stop (a first version, H_r = 1 there, changed the command near Case 2's loaded
mode; with it the perturbed draw nearest the worst corner, whose frozen loop grows at 3.9 1/s at
26.8 Hz, stopped on a wheel lift-off at 4.0 s). Inside the band r keeps H, the causal design whose accuracy the structure needs: an exact inverse there would invert the specimen's
own lightly damped mode (Case 1's sprung mass: 2.65 Hz, -0.35 %), whose response is not the
steady state a frequency response describes (measured: it rang, the midspan RMSD went from
0.50 % to 1.44 %). c enters outside the loop (it depends on nothing measured), so the loop
check is unchanged. :mod:`.design` chooses f_stop.

>>> f = np.array([0.0, 10.0, 15.0, 20.0]); taper(f, 20.0).round(3).tolist()
[1.0, 1.0, 0.5, 0.0]
"""

from __future__ import annotations

import numpy as np

from ..errors import VbcsError
from .bandlimit import FADE, fade_in

__all__ = ["taper", "response", "peak_gain", "track_under", "corrections", "Preview", "preview_of"]

PAD = 1.0  # s of the track before the start and after the end in the non-causal filter (its response is shorter)


def taper(f, f_stop) -> np.ndarray:
    """L(f): 1 up to f_stop / 2, (1 + cos(pi (f - f_stop / 2) / (f_stop / 2))) / 2 up to f_stop, then 0."""
    f, half = np.abs(np.asarray(f, dtype=float)), 0.5 * float(f_stop)
    return np.where(f <= half, 1.0, np.where(f >= f_stop, 0.0, 0.5 + 0.5 * np.cos(np.pi * (f - half) / half)))


def response(G, f, f_stop, H, band) -> np.ndarray:
    """H_r = H + S L (1 / G - H) at f (Hz): G the plant there, H the compensator, ``band`` its band (Hz;
    module doc)."""
    W = taper(f, f_stop) * (1.0 - taper(f, 2.0 * band))
    return H + W * (1.0 / np.where(W > 0, G, 1.0) - H)


def peak_gain(plant, f_stop, H, band, dt, size=1 << 14) -> float:
    """||h_r||_1: the l1 norm of H_r's (two-sided) impulse response, the bound on how much it amplifies the
    peaks of the roughness' rate and acceleration (as :func:`~.bandlimit.peak_gain` for H); ``H(f)``."""
    f = np.fft.rfftfreq(size, dt)
    return float(np.abs(np.fft.irfft(response(plant.own(f), f, f_stop, H(f), band), size)).sum())


def track_under(setup, xs, vs, t) -> np.ndarray:
    """(len(t), actuators): the roughness (m, up) under each vertical displacement-controlled actuator's
    contacts (their mean, as the targets take it) at times t, on the scenario's motion law; 0 for the
    others. ``vs``: the numerical vehicle's system (its ``contact_x``)."""
    t = np.asarray(t, dtype=float)
    x = vs.contact_x[xs.contacts][None, :] + np.asarray(setup.law.position(t), dtype=float)[:, None]
    r = np.asarray(setup.profile(x.ravel()), dtype=float).reshape(x.shape) @ xs.mean().T
    return r * (np.asarray(xs.vertical) & ~np.asarray(xs.force_controlled))[None, :]


def corrections(r, H_r, H, dt, pad) -> np.ndarray:
    """c = (H_r - H) r for a series r (steps, actuators) whose first and last ``pad`` samples are the track
    beyond the test; ``H_r``, ``H``: functions of f (Hz). By FFT over the padded series (circular only in
    the pads, which are dropped)."""
    size = 1 << int(np.ceil(np.log2(r.shape[0])))
    f = np.fft.rfftfreq(size, dt)
    c = np.fft.irfft((H_r(f) - H(f))[:, None] * np.fft.rfft(r, size, axis=0), size, axis=0)[: r.shape[0]]
    return c[pad: r.shape[0] - pad]


class Preview:
    """The corrections c_k of steps k = 0, 1, ... (module doc), faded in after the start; 0 after the last."""

    def __init__(self, c, dt, f_stop, fade=FADE):
        self.c, self.dt, self.f_stop = np.asarray(c, dtype=float), float(dt), float(f_stop)
        if not np.all(np.isfinite(self.c)):
            raise VbcsError(f"the track's preview up to {f_stop:g} Hz is not finite: check the identified plant")
        self.fade_steps = max(1, int(round(float(fade) / self.dt)))

    @classmethod
    def design(cls, setup, xs, vs, plant, f_stop, compensator_response, band):
        """The test's preview: the roughness under every actuator from PAD before the start to PAD after
        t_end, H_r on the identified plant, H the test's compensator (``compensator_response(f)``) of
        ``band`` Hz."""
        dt = setup.dt
        pad = int(round(PAD / dt))
        steps = int(np.ceil(setup.t_end / dt)) + 2
        k = np.arange(-pad, steps + pad)
        r = track_under(setup, xs, vs, k * dt)
        mean = r.mean(axis=0)
        c = corrections(r - mean, lambda f: response(plant.own(f), f, f_stop, compensator_response(f), band),
                        compensator_response, dt, pad)
        return cls(c, dt, f_stop)

    def at(self, k) -> np.ndarray:
        """phi_k c_k: the correction added to step k's command (k >= 1 in the test)."""
        if k >= self.c.shape[0]:
            return np.zeros(self.c.shape[1])
        return fade_in(k, self.fade_steps) * self.c[k]


def preview_of(setup, xs, plant, design, compensator) -> Preview:
    """The test's preview (module doc) on the identified ``plant``, for the ``design``'s band and f_stop and
    the test's ``compensator`` (its H: :func:`~.loopcheck.compensator_tf`)."""
    from scipy import signal

    from ..vehicle.matrices import vehicle_system
    from .loopcheck import compensator_tf

    b, a = compensator_tf(compensator)
    vs = vehicle_system(setup.vehicle.without_car(xs.car)[0])
    return Preview.design(setup, xs, vs, plant, design.preview,
                          lambda f: signal.freqz(b, a, worN=f, fs=1.0 / setup.dt)[1], design.band)
