"""The divergence guard: a sampled row is physical, or the run stops at once.

Every channel must be finite. Vertical displacements (midspan, bodies, bogies, contacts)
must stay within

    B = 0.1 L + 2 max|r| + 1 m,

L the span length and max|r| a bound on the roughness (:meth:`Profile.bound`): a tenth of
the span is ~100 times any elastic deflection a bridge survives, and a vehicle rides on
the deck plus the roughness. Midspan deflections must also stay within 300 times the
vehicle's static midspan deflection (``static``, :func:`vbcs_mb.analysis.static_midspan_deflection`):
the physical scale of the result, so a run whose DAF reads 300 is stopped as diverged
whatever the span. Pitches must stay within 1 rad. Velocities, accelerations
forces and the actuator channels (whose limits the hybrid loop's command gate enforces)
are only checked for finiteness. A diverging explicit scheme grows
geometrically (x1.3 a step in the case that prompted this guard), so a loose bound costs
a few steps of detection, never a wrong result.

>>> from vbcs_mb.bridge.spec import BridgeSpec
>>> g = Guard(["span1.mid.disp", "span1.mid.acc", "car1.body.pitch"], BridgeSpec(1, 25.0, 2303.0, 8.323e9), 0.0)
>>> g.limits.tolist()
[3.5, inf, 1.0]
>>> g.first_violation(np.array([[0.0, 1e3, 0.1], [0.0, np.nan, 0.1]]))
(1, 'span1.mid.acc', nan)
"""

from __future__ import annotations

import numpy as np

PITCH_LIMIT = 1.0  # rad
#: a midspan deflection beyond STATIC_FACTOR x the vehicle's static midspan deflection is divergence, not a
#: result (a DAF of 300: the dynamic amplification of any crossing is a few at most)
STATIC_FACTOR = 300.0


def roughness_bound(setup) -> float:
    """A bound on |r| (m) over the run: the profile's own, or sampled every 5 cm (at most 10^5
    points) if it has none; non-finite values are left to the guard's finiteness check."""
    prof = setup.profile
    if hasattr(prof, "bound"):
        b = float(prof.bound())
    else:
        lo, hi = -setup.vehicle.length - 1.0, setup.speed * setup.t_end + 1.0
        x = np.linspace(lo, hi, int(min(1e5, max(2.0, (hi - lo) / 0.05))))
        with np.errstate(invalid="ignore"):
            b = float(np.nanmax(np.abs(np.asarray(prof(x), dtype=float)), initial=0.0))
    return b if np.isfinite(b) else 0.0


def static_scale(setup) -> float:
    """The vehicle's largest static midspan deflection (m) on one span: the guard's physical scale."""
    from .analysis import static_midspan_deflection

    try:
        return static_midspan_deflection(setup)
    except (ValueError, IndexError):  # a vehicle without contacts
        return 0.0


def displacement_bound(bridge, roughness_bound: float) -> float:
    """B (m): the largest vertical displacement taken as physical."""
    return 0.1 * bridge.span_length + 2.0 * roughness_bound + 1.0


class Guard:
    """Per-channel limits for the rows of ``names`` (the output channels, without ``t``)."""

    def __init__(self, names, bridge, roughness_bound: float, static: float = 0.0):
        self.names = list(names)
        B = displacement_bound(bridge, roughness_bound)
        mid = min(B, STATIC_FACTOR * static) if static > 0 else B
        self.limits = np.array([mid if n.endswith(".mid.disp") else _limit(n, B) for n in self.names])

    def first_violation(self, rows: np.ndarray):
        """(row index, channel, value) of the first sample out of bounds in ``rows`` (m, k), or None."""
        ok = np.abs(rows) <= self.limits  # NaN compares False
        if ok.all():
            return None
        i, j = np.argwhere(~ok)[0]
        return int(i), self.names[int(j)], float(rows[i, j])

    def message(self, t: float, channel: str, value: float) -> str:
        j = self.names.index(channel)
        what = "is not finite" if not np.isfinite(value) else f"= {value:.3g}, beyond {self.limits[j]:.3g}"
        return f"the solution diverged at t = {t:.4f} s: {channel} {what}"


def _limit(name: str, B: float) -> float:
    if name.endswith(".pitch"):
        return PITCH_LIMIT
    if name.endswith(".disp"):
        return B
    return np.inf
