"""A roughness profile as a step sees it: r and r' averaged over the contact's travel in one step.

A step of dt moves a contact by a = V dt along the track. Sampling r and r' at the step's
points aliases whatever varies faster than that: a profile tabulated every 50 mm (its slope
jumps at every point) under a contact moving 100 mm a step gives the damper force c V r'
the slope of whichever segment the step lands on. The box average over the travel,

    r_a(x)  = (1 / a) int_{x - a/2}^{x + a/2} r(s) ds,
    r_a'(x) = (r(x + a/2) - r(x - a/2)) / a           (exactly the derivative of r_a),

is what the step's impulse needs (c int V r' dt over the step = c (r(x1) - r(x0)) exactly),
removes the aliasing (an anti-alias filter of the spatial band), and differs from r by
a^2 r'' / 24 where r is smooth: second order in dt like the integrators, so a run's step
refinement (:mod:`vbcs_mb.verification`) converges to the profile itself.

- harmonic profiles: each harmonic scaled by sinc(k a / 2) (exact);
- tabulated (piecewise-linear) profiles: exact, from the profile's cumulative integral;
- any other profile: the average of 16 midpoint samples, the slope exact as above.

>>> from vbcs_mb.roughness import TabulatedProfile
>>> p = TabulatedProfile([0.0, 1.0, 2.0], [0.0, 1.0, 0.0])   # a 1 m high tent
>>> q = averaged(p, 0.5)
>>> round(float(q(1.0)), 4), float(q.slope(1.0)), float(q.slope(0.5))   # the top rounded, the slopes secants
(0.875, 0.0, 1.0)
"""

from __future__ import annotations

import numpy as np

from .roughness import GeneratedProfile, HarmonicProfile, Profile, Smooth, TabulatedProfile

TABLE_DX = 0.02  # m: the table spacing smooth profiles need (the shortest ISO wavelength 0.35 m / 17)


def averaged(profile, a: float) -> Profile:
    """``profile`` box-averaged over a window of ``a`` m (a <= 0: the profile itself)."""
    if not a > 0 or profile is None or isinstance(profile, Smooth):
        return profile
    if isinstance(profile, GeneratedProfile):
        profile = profile.made
    if isinstance(profile, HarmonicProfile):
        k = 2 * np.pi * profile.wavenumbers
        return HarmonicProfile(profile.amplitudes * np.sinc(k * a / (2 * np.pi)), profile.wavenumbers,
                               profile.phases)  # np.sinc(u) = sin(pi u) / (pi u)
    if isinstance(profile, TabulatedProfile):
        return _AveragedTable(profile, a)
    return _AveragedSamples(profile, a)


def resolution(profile) -> float:
    """The table spacing (m) that resolves ``profile``: TABLE_DX, finer for a table of closer points."""
    if isinstance(profile, (TabulatedProfile, _AveragedTable)):
        x = profile.x if isinstance(profile, TabulatedProfile) else profile.base.x
        return min(TABLE_DX, 0.5 * float(np.min(np.diff(x))))
    return TABLE_DX


class _AveragedTable(Profile):
    """A piecewise-linear profile's box average (piecewise quadratic, C1), exact."""

    def __init__(self, base: TabulatedProfile, a: float):
        self.base, self.a = base, float(a)
        seg = 0.5 * (base.r[1:] + base.r[:-1]) * np.diff(base.x)
        self._cum = np.concatenate([[0.0], np.cumsum(seg)])  # int_{x0}^{x_i} r

    def _integral(self, x):
        """int_{-inf}^{x} r (r = 0 outside the table)."""
        b = self.base
        x = np.asarray(x, dtype=float)
        xc = np.clip(x, b.x[0], b.x[-1])
        i = np.clip(np.searchsorted(b.x, xc, side="right") - 1, 0, b.x.size - 2)
        u = xc - b.x[i]
        return self._cum[i] + b.r[i] * u + 0.5 * b._segment_slope[i] * u * u

    def __call__(self, x):
        h = 0.5 * self.a
        return (self._integral(np.asarray(x) + h) - self._integral(np.asarray(x) - h)) / self.a

    def slope(self, x):
        h = 0.5 * self.a
        return (self.base(np.asarray(x) + h) - self.base(np.asarray(x) - h)) / self.a

    def bound(self) -> float:
        return self.base.bound()


class _AveragedSamples(Profile):
    """Any profile's box average by 16 midpoint samples; the slope as the exact secant."""

    def __init__(self, base, a: float, samples: int = 16):
        self.base, self.a = base, float(a)
        self._u = (np.arange(samples) + 0.5) / samples - 0.5

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return np.mean([np.asarray(self.base(x + u * self.a), dtype=float) for u in self._u], axis=0)

    def slope(self, x):
        x = np.asarray(x, dtype=float)
        return (np.asarray(self.base(x + 0.5 * self.a)) - np.asarray(self.base(x - 0.5 * self.a))) / self.a

    def bound(self) -> float:
        return self.base.bound()
