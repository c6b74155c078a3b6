"""One source for the bridge's geometry and its beam element, and the track's roughness table: both
engines, the analysis, the recordings and the compiled coupling kernel use these.

Track: spans numbered from 0 in the direction of travel, span j starting at ``j * pitch``
(``pitch`` = span length, plus the gap between separate spans); each span cut into ``ne``
elements of length ``h``. Element: Euler-Bernoulli, cubic Hermite shape functions on the
node DOFs ``[w_i, w'_i, w_j, w'_j]`` (deflection in m, rotation in rad).

The functions are written with plain arithmetic and numpy ufuncs only, so the same code
runs on scalars (and compiles with numba: :mod:`vbcs_mb.engines.coupling` jit-compiles
:func:`element_at` and :func:`hermite_terms`) and on arrays (vectorised numpy).

>>> from vbcs_mb.bridge.spec import BridgeSpec
>>> on, e, xi = locate(BridgeSpec(2, 25.0, 2303.0, 8.323e9), [-1.0, 0.0, 12.6, 25.0, 25.005, 30.0])
>>> on.tolist(), e.tolist(), xi.round(6).tolist()
([False, True, True, True, False, True], [0, 0, 25, 49, 0, 59], [0.0, 0.0, 0.2, 1.0, 0.0, 0.98])
>>> N, Nx = hermite(np.array([0.5]), 2.0)
>>> N.tolist(), Nx.tolist()
([[0.5, 0.25, 0.5, -0.25]], [[-0.75, -0.25, 0.75, -0.25]])
>>> k_e(1.0, 1.0)[0].tolist(), m_e(420.0, 1.0)[0].tolist()
([12.0, 6.0, -12.0, 6.0], [156.0, 22.0, 54.0, -13.0])
"""

from __future__ import annotations

import numpy as np


def element_at(x, pitch, L, ne, spans, h):
    """(on, e, xi) for track positions x (m): on a span or not (approach, gaps, exit), the global
    element index (a float; any value where ``on`` is False) and the local coordinate in [0, 1].
    A position exactly at a span's end belongs to that span's last element (xi = 1)."""
    j = np.floor(x / pitch)
    s = x - j * pitch
    on = (j >= 0) & (j < spans) & (s <= L)
    k = np.minimum(np.maximum(np.floor(s / h), 0.0), ne - 1)
    xi = np.minimum(np.maximum(s / h - k, 0.0), 1.0)
    return on, j * ne + k, xi


def element_at_one(x, ip, pitch, L, ne, spans, ih):
    """:func:`element_at` for one position by the reciprocals ``ip`` = 1/pitch and ``ih`` = 1/h (the compiled
    contact kernel's lookup): the same element and xi up to rounding (at an element's end xi = 1 of one element
    or 0 of the next: the same weights), without two chained divisions, and with the built-in min and max in
    place of numpy's, which test each value for NaN (a compare and a branch per contact); a NaN position is off
    the spans either way (``on`` False, e and xi unused)."""
    j = np.floor(x * ip)
    s = x - j * pitch
    on = (j >= 0) & (j < spans) & (s <= L)
    k = min(max(np.floor(s * ih), 0.0), ne - 1.0)
    xi = min(max(s * ih - k, 0.0), 1.0)
    return on, j * ne + k, xi


def hermite_terms(xi, h):
    """The shape functions N1..N4 and their x-derivatives N1'..N4' at local xi (8 values)."""
    x2 = xi * xi
    x3 = x2 * xi
    return (1 - 3 * x2 + 2 * x3, h * (xi - 2 * x2 + x3), 3 * x2 - 2 * x3, h * (x3 - x2),
            (-6 * xi + 6 * x2) / h, 1 - 4 * xi + 3 * x2, (6 * xi - 6 * x2) / h, 3 * x2 - 2 * xi)


def mode_polynomials(Pe, h):
    """The mode weights of elements (..., 4) of DOF values [w_i, w'_i, w_j, w'_j] as cubics in the local xi:
    psi = N(xi) Pe = c0 + c1 xi + c2 xi^2 + c3 xi^3, as (..., 4) = [c0, c1, c2, c3] (the Hermite N of
    :func:`hermite_terms` multiplied out once; :func:`cubic_and_slope` evaluates psi and its slope, psi' =
    (dpsi/dxi) / h, by Horner's rule: the same values up to rounding, tests/test_blocks.py).

    >>> mode_polynomials(np.array([1.0, 0.0, 0.0, 0.0]), 2.0).tolist()  # N1 = 1 - 3 xi^2 + 2 xi^3
    [1.0, 0.0, -3.0, 2.0]
    """
    P0, P1, P2, P3 = np.moveaxis(np.asarray(Pe, dtype=float), -1, 0)
    c1 = h * P1
    c2 = -3.0 * P0 - 2.0 * c1 + 3.0 * P2 - h * P3
    c3 = 2.0 * P0 + c1 - 2.0 * P2 + h * P3
    return np.ascontiguousarray(np.stack([P0, c1, c2, c3], -1))


def cubic_and_slope(c0, c1, c2, c3, xi):
    """(p, dp/dxi) of p = c0 + c1 xi + c2 xi^2 + c3 xi^3 by one Horner pass (the contact kernel's mode weight
    psi and, divided by h, its slope psi' from :func:`mode_polynomials`' coefficients).

    >>> cubic_and_slope(1.0, 0.0, -3.0, 2.0, 0.5)  # N1 at the middle of an element
    (0.5, -1.5)
    """
    p = c3 * xi + c2
    dp = c3 * xi + p
    p = p * xi + c1
    dp = dp * xi + p
    return p * xi + c0, dp


def hermite(xi, h):
    """Shape functions N (..., 4) and their x-derivatives dN/dx (..., 4) at local xi in [0, 1]."""
    xi = np.asarray(xi, dtype=float)
    t = hermite_terms(xi, np.broadcast_to(np.asarray(h, dtype=float), xi.shape))
    return np.stack(t[:4], -1), np.stack(t[4:], -1)


class RoughnessTable:
    """r(x), r'(x) of a profile on [x_min, x_max] at spacing dx, cubic Hermite in between.

    ``travel`` (m, the contact's travel in one step, V dt): the table holds the profile
    box-averaged over it (:func:`vbcs_mb.travel.averaged`), so a step never samples a slope
    that varies within its own travel. The spacing is dx or the profile's own resolution
    (half its point spacing for a table of points), whichever is finer. With dx = 0.02 m
    and the shortest wavelength 1/2.83 m, the interpolation error is about
    (2 pi dx / lambda)^4 / 384 = 4e-5 of the amplitude.
    """

    def __init__(self, profile, x_min, x_max, dx=0.02, travel=0.0):
        from ..travel import averaged, resolution

        dx = min(dx, resolution(profile))
        profile = averaged(profile, travel)
        n = int(np.ceil((x_max - x_min) / dx)) + 2
        self.x0, self.dx = float(x_min), float(dx)
        x = self.x0 + dx * np.arange(n)
        self.r = np.ascontiguousarray(profile(x), dtype=float)  # contiguous: one compiled specialisation
        self.rx = np.ascontiguousarray(profile.slope(x), dtype=float)

    def evaluate(self, x):
        """(r, r') at positions x (numpy; the compiled loop uses :func:`table_at`)."""
        s = (np.asarray(x, dtype=float) - self.x0) / self.dx
        k = np.clip(np.floor(s).astype(np.int64), 0, self.r.size - 2)
        t = np.clip(s - k, 0.0, 1.0)
        t2, t3 = t * t, t * t * t
        r0, r1, d0, d1 = self.r[k], self.r[k + 1], self.rx[k] * self.dx, self.rx[k + 1] * self.dx
        r = (1 - 3 * t2 + 2 * t3) * r0 + (t - 2 * t2 + t3) * d0 + (3 * t2 - 2 * t3) * r1 + (t3 - t2) * d1
        rx = ((-6 * t + 6 * t2) * (r0 - r1) + (1 - 4 * t + 3 * t2) * d0 + (3 * t2 - 2 * t) * d1) / self.dx
        return r, rx


def table_at(x, x0, dx, r, rx):
    """(r, r') at position x by cubic Hermite interpolation of the roughness table."""
    n = r.size
    s = (x - x0) / dx
    k = min(max(int(np.floor(s)), 0), n - 2)
    t = min(max(s - k, 0.0), 1.0)
    t2, t3 = t * t, t * t * t
    h00, h10 = 1 - 3 * t2 + 2 * t3, t - 2 * t2 + t3
    h01, h11 = 3 * t2 - 2 * t3, t3 - t2
    d00, d10 = (-6 * t + 6 * t2) / dx, 1 - 4 * t + 3 * t2
    d01, d11 = (6 * t - 6 * t2) / dx, 3 * t2 - 2 * t
    return (h00 * r[k] + h10 * dx * rx[k] + h01 * r[k + 1] + h11 * dx * rx[k + 1],
            d00 * r[k] + d10 * rx[k] + d01 * r[k + 1] + d11 * rx[k + 1])


def k_e(EI: float, h: float) -> np.ndarray:
    """Bending stiffness of one element (N/m, N, N m)."""
    return EI / h**3 * np.array(
        [[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
         [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]]
    )


def m_e(m: float, h: float) -> np.ndarray:
    """Consistent mass of one element (kg, kg m, kg m^2)."""
    return m * h / 420.0 * np.array(
        [[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
         [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]]
    )


def locate(spec, x):
    """(on, e (int), xi) of track positions x on the bridge ``spec`` (a BridgeSpec); off the spans
    e is 0, a valid dummy to be masked with ``on``."""
    on, e, xi = element_at(np.asarray(x, dtype=float), spec.pitch, spec.span_length, spec.elements_per_span,
                           spec.spans, spec.span_length / spec.elements_per_span)
    return on, np.where(on, e, 0.0).astype(np.int64), np.where(on, xi, 0.0)
