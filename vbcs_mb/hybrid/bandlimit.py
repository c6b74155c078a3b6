"""Band-limited compensation: invert the actuator only inside a band, so commands stay followable.

An exact inverse 1/T(s) = e^{tau s} (1 + a1 s + a2 s^2) of the actuator of paper Eq. (15)
has a gain that grows as s^2: 1.9 / 4.8 / 9.8 at 20 / 50 / 79 Hz, and its order-3 stencil
sums |c_j| = 368 at dt = 1 ms, so a rough target (a kink in a tabulated profile, a span
gap) comes out as a command at 6-10 m/s, while lab actuators move at about 1 m/s
(docs/actuators.md). A band-limited compensator instead commands

    u = H x,   H(z) = 1 + Q(z) F(z),

the target plus a correction that is the compensation inside the band and fades out
beyond it:

- F: a Butterworth low-pass of order 3 at ``ROLL_OFF`` x the band (bilinear, prewarped,
  the :class:`~vbcs_mb.hybrid.blocks.LowPass` block), DC gain 1;
- Q(z) = sum_{k<taps} q_k z^-k: a short FIR fitted (:func:`fit_taps`) so that 1 + Q F
  matches the ideal compensator C (the exact inverse, or the polynomial extrapolator) in
  least squares over 0..band Hz, exactly at DC. Q's lead makes up for F's lag in the band.

Beyond the band H -> 1: the command is the target, as without compensation (rather than
0, which would track worse than no compensation at all). An LTI filter commutes with
differencing, so the peaks of the command's rate and acceleration are bounded by the
target's:

    max_k |u_k - u_{k-1}| <= ||h||_1 max_k |x_k - x_{k-1}|     (the same for 2nd differences),

||h||_1 = sum |h_k| the l1 norm of H's impulse response (:func:`peak_gain`). Bode's
gain-phase relation sets the price: a lead of 2 xi / w = 14.3 ms that is right up to the
band needs a gain bump above it (3.7 at 20 Hz below, where the exact inverse has 1.9 and
then grows to 9.8 at 79 Hz); the narrower the band, the smaller the bump and the larger
the in-band error (docs/actuators.md).

>>> from vbcs_mb.hybrid.compensators import Inverse
>>> bl = BandLimited(Inverse(1.5, 210.0, 0.5e-3, 1e-3).response, 1e-3, 6.0)
>>> bl.weights.round(3).tolist()     # extrapolate F x by F's 17.7 ms lag and differentiate: 1/T - 1
[278.631, -545.47, 266.839]
>>> round(bl.gain(), 2)                 # ||h||_1
4.71
>>> f = np.array([2.0, 6.0, 20.0, 79.0]); s = 2j * np.pi * f
>>> T = 210.0**2 / (s * s + 2 * 1.5 * 210.0 * s + 210.0**2)     # lead tau - dt/2 = 0
>>> abs(bl.response(f) * T - 1).round(3).tolist(), abs(bl.response(f)).round(2).tolist()
([0.025, 0.054, 1.801, 1.132], [1.0, 1.16, 3.68, 1.16])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..errors import VbcsError
from .blocks import LowPass, positive, vector

__all__ = ["ROLL_OFF", "TAPS", "FADE", "band_lowpass", "fit_taps", "peak_gain", "frequency_response", "fade_in",
           "BandState", "BandLimited"]

ROLL_OFF = 3.0  # the low-pass F sits at ROLL_OFF x the band (order 3)
TAPS = 3  # taps of the fitted FIR Q
FADE = 0.02  # s, compensation faded in after a reset (see fade_in)


# ------------------------------------------------------------------ the math

def band_lowpass(band, dt, n=None, notches=()):
    """The low-pass F of a band-limited compensator: Butterworth order 3 at ROLL_OFF x band, then a
    notch (``scipy.signal.iirnotch``, quality factor Q: -3 dB over f0 / Q) at each (f0 Hz, Q) of
    ``notches`` (a lightly damped mode of the loaded plant above the band: the correction Q F then
    does not excite it; docs/actuator-csi.md)."""
    band, dt = positive("compensation band", band), positive("compensator dt", dt)
    if not ROLL_OFF * band < 0.5 / dt:
        raise VbcsError(f"compensation band {band:g} Hz must be below {0.5 / dt / ROLL_OFF:g} Hz "
                        f"(its low-pass at {ROLL_OFF:g} x the band must be below the Nyquist frequency)")
    lp = LowPass(ROLL_OFF * band, dt, order=3, n=n)
    for f0, q in notches:
        if not 0 < f0 < 0.5 / dt:
            raise VbcsError(f"compensation notch at {f0:g} Hz must be between 0 and {0.5 / dt:g} Hz")
        b, a = signal.iirnotch(f0, q, fs=1.0 / dt)
        lp.sos = np.vstack([lp.sos, signal.tf2sos(b, a)])  # the block runs any second-order sections
    return lp


def frequency_response(sos, taps, f, dt, direct=1.0) -> np.ndarray:
    """H(e^{i 2 pi f dt}) = direct + Q F at frequencies f (Hz), for the low-pass ``sos`` and FIR ``taps``.

    >>> sos = signal.butter(3, 18.0, fs=1e3, output="sos")
    >>> abs(frequency_response(sos, np.array([1.0]), np.array([0.0, 18.0]), 1e-3, direct=0.0)).round(4).tolist()
    [1.0, 0.7071]
    """
    f = np.atleast_1d(np.asarray(f, dtype=float))
    _, F = signal.sosfreqz(sos, worN=f, fs=1.0 / dt)
    Q = np.exp(-2j * np.pi * f[:, None] * dt * np.arange(len(taps))[None, :]) @ np.asarray(taps, dtype=float)
    return direct + Q * F


def fit_taps(C, band, dt, sos, taps=3, points=64, direct=1.0) -> np.ndarray:
    """FIR taps q_0..q_{taps-1} with direct + Q(f) F(f) ~ C(f) over f in [0, band] Hz, exact at DC.

    q = argmin sum_i |Q(f_i) F(f_i) - (C(f_i) - direct)|^2 over ``points`` frequencies f_i
    evenly in [0, band], Q(f) = sum_k q_k e^{-i 2 pi f k dt}, subject to
    sum_k q_k = C(0) - direct =: c (F(0) = 1). Eliminating q_0 = c - sum_{k>=1} q_k leaves the
    real least-squares problem

        sum_{k>=1} q_k (e^{-i w_i k dt} - 1) F_i  =  C_i - direct - c F_i,   w_i = 2 pi f_i,

    real and imaginary parts stacked. ``C`` is a function of f (Hz) returning complex gains,
    real at DC. A fit to the derivative C = i 2 pi f (direct 0) at 6 Hz (F at 18 Hz,
    dt = 1 ms) gives taps summing to 0, a differentiator with F's 17.7 ms lag taken out:

    >>> sos = signal.butter(3, 18.0, fs=1e3, output="sos")
    >>> q = fit_taps(lambda f: 2j * np.pi * f, 6.0, 1e-3, sos, direct=0.0)
    >>> q.round(2).tolist(), round(float(q.sum()), 9)
    ([18212.71, -35575.49, 17362.78], 0.0)
    """
    if int(taps) != taps or taps < 1:
        raise VbcsError(f"band-limited compensation needs taps >= 1, got {taps!r}")
    f = np.linspace(0.0, band, int(points))
    _, F = signal.sosfreqz(sos, worN=f, fs=1.0 / dt)
    c0 = complex(C(np.zeros(1))[0])
    if abs(c0.imag) > 1e-12 * max(1.0, abs(c0)):
        raise VbcsError(f"the ideal compensator must be real at DC, got {c0}")
    c = c0.real - direct
    if taps == 1:
        return np.array([c])
    k = np.arange(1, int(taps))
    A = (np.exp(-1j * np.outer(2 * np.pi * f * dt, k)) - 1.0) * F[:, None]
    b = C(f) - direct - c * F
    q = np.linalg.lstsq(np.vstack([A.real, A.imag]), np.concatenate([b.real, b.imag]), rcond=None)[0]
    return np.concatenate([[c - q.sum()], q])


def peak_gain(sos, taps, steps=20000, direct=1.0) -> float:
    """||h||_1 = sum_k |h_k|, h the impulse response of direct + Q F (its first ``steps`` samples).

    The bound on how much H can amplify the peak of any input, and (H commuting with
    differences) the peak rate and the peak second difference (acceleration) of a target.
    Even a plain low-pass can exceed 1 (its impulse response changes sign; its step
    overshoots): Butterworth order 2 at 18 Hz, dt = 1 ms gives 1.091, order 3:

    >>> round(peak_gain(signal.butter(3, 18.0, fs=1e3, output="sos"), np.ones(1), direct=0.0), 3)
    1.199
    """
    x = np.zeros(int(steps))
    x[0] = 1.0
    h = np.convolve(signal.sosfilt(sos, x), np.asarray(taps, dtype=float))[: int(steps)]
    h[0] += direct
    return float(np.abs(h).sum())


def fade_in(k, steps) -> float:
    """phi_k = (1 - cos(pi k / steps)) / 2 for k < steps, then 1: the weight of the compensation
    k steps after a reset.

    At the start the actuator is at rest at x0 while the target already moves at rate r: a
    compensator that leads by L would jump by L r in one step (14.3 ms x 30 mm/s = 0.43 mm,
    i.e. 0.43 m/s and 430 m/s^2 at dt = 1 ms). Faded in over T = steps dt the extra rate
    is at most (pi / 2) L r / T and the extra acceleration (pi^2 / 2) L r / T^2
    (0.034 m/s and 5.3 m/s^2 for T = 20 ms).

    >>> [round(fade_in(k, 4), 12) for k in (0, 2, 4, 9)]
    [0.0, 0.5, 1.0, 1.0]
    """
    return 1.0 if k >= steps else float(0.5 - 0.5 * np.cos(np.pi * k / steps))


# --------------------------------------------------------------- the block

@dataclass
class BandState:
    filt: object  # the low-pass' FilterState
    past: np.ndarray  # (taps, n): the last filtered targets, newest first
    k: int = 0  # steps since the reset (fade-in)

    def clone(self) -> "BandState":
        return BandState(self.filt.clone(), self.past.copy(), self.k)


class BandLimited:
    """A compensator ``step(target, measured=None) -> command`` that is the ideal compensator
    ``C`` (a function of f in Hz, e.g. :meth:`Inverse.response`) inside ``band`` Hz and the
    plain target beyond it: command = x + phi_k Q F x, see the module doc and :func:`fade_in`.
    ``notches``: (f0 Hz, Q) pairs in F (:func:`band_lowpass`); ``weights``: Q's taps as designed
    elsewhere (:mod:`vbcs_mb.hybrid.design`) instead of fitted to ``C``.

    Every block of :mod:`~vbcs_mb.hybrid.control` carries its dt and keeps its state in a
    dataclass with clone(); ``reset(x0, rate)`` puts it on the straight past x0 - j dt rate
    (at rest when rate = 0), so a loop that starts moving does not see a step.
    """

    def __init__(self, C, dt, band, n=None, taps=None, fade=FADE, notches=(), weights=None):
        self.lowpass = band_lowpass(band, dt, n, notches)
        self.dt, self.band, self.n = self.lowpass.dt, float(band), n
        self.notches = tuple(notches)
        self.weights = (np.asarray(weights, dtype=float) if weights is not None
                        else fit_taps(C, self.band, self.dt, self.lowpass.sos, taps or TAPS))
        self.fade_steps = max(1, int(round(float(fade) / self.dt)))
        self.state = None

    def gain(self) -> float:
        """||h||_1 (:func:`peak_gain`): the bound on the amplification of peak rate and acceleration."""
        return peak_gain(self.lowpass.sos, self.weights)

    def response(self, f) -> np.ndarray:
        """H = 1 + Q F at f (Hz)."""
        return frequency_response(self.lowpass.sos, self.weights, f, self.dt)

    def reset(self, x0=0.0, rate=0.0) -> None:
        past = self.lowpass.reset(x0, rate, keep=self.weights.size)
        self.state = BandState(self.lowpass.state, past)

    def step(self, target, measured=None) -> np.ndarray:
        x = vector(target, self.n, "target")
        if self.state is None:
            self.reset(x)
        s = self.state
        self.lowpass.state = s.filt  # the low-pass never mutates a state in place
        past = np.concatenate([self.lowpass(x)[None, :], s.past[:-1]])
        u = x + fade_in(s.k + 1, self.fade_steps) * (self.weights @ past)
        self.state = BandState(self.lowpass.state, past, s.k + 1)
        return u
