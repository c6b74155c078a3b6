"""How large the side view draws what moves: the exaggeration of vertical displacements (a 1-2-5 number that
draws the static midspan deflection about 1 m, no larger than keeps every body clear of the track), the deck's
own, the force arrows' scale, and the grid of the drawn running surface; from the setup alone
(:class:`~vbcs_mb.record.sideview.SideView` draws with them)."""

from __future__ import annotations

import numpy as np

from ..analysis import static_loads, static_midspan_deflection
from .style import nice, nice_floor

ROUGHNESS_GRID = 0.1  # m: spacing of the drawn running surface
MAX_STRETCH = 5.0  # the overview's height stretch at most: beyond it cars read as bars


def track_grid(setup) -> np.ndarray:
    """Track positions (m) from behind the vehicle's start to beyond its end, every ROUGHNESS_GRID."""
    half = max([b.size[0] / 2 for b in setup.vehicle.bodies], default=0.0)
    lo = -(setup.vehicle.length + half) - 2.0
    hi = setup.speed * setup.t_end + half + 2.0
    return np.arange(lo, hi + ROUGHNESS_GRID / 2, ROUGHNESS_GRID)


def is_smooth(profile) -> bool:
    from ..roughness import Smooth

    if profile is None or isinstance(profile, Smooth):
        return True
    return not np.any(np.asarray(profile(np.linspace(-50.0, 500.0, 97)), dtype=float))


def default_exaggeration(setup, deflection=None, roughness_peak=None) -> float:
    """E: nice(1 m / static midspan deflection), at most the largest 1-2-5 number that keeps bodies off the track.

    A body's drawn bottom clears the drawn track while E |z| < its clearance c (height - half its
    drawn height), z being the displacement of its bottom edge relative to the track under it.
    Bound used: |z| <= 1.5 max |r| + d (1 + 2 l / L), with r the roughness over the run (the
    suspension passes it), d the static midspan deflection, l half the body's length and L the
    span (a long body bridging a sagging span: its ends sit over the supports while it rides down
    with the deck). Checked on the shipped cases by tests/test_record_viz.py. Case 1 (d = 2.21 mm,
    |r| <= 4.5 mm, c = 0.5 m): 50; Case 2 (d = 12.3 mm, smooth, 22.8 m bodies 0.95 m above the
    rail, bogies 0.35 m): 20.
    """
    d = static_midspan_deflection(setup) if deflection is None else deflection
    if roughness_peak is None:
        roughness_peak = 0.0 if is_smooth(setup.profile) else float(np.max(np.abs(setup.profile(track_grid(setup)))))
    E = nice(1.0 / max(d, 1e-9))
    L = setup.bridge.span_length
    for b in setup.vehicle.bodies:
        c, z = b.height - b.size[1] / 2, 1.5 * roughness_peak + d * (1 + b.size[0] / L)
        if c > 0 and z > 0:
            E = min(E, nice_floor(c / z))
    return E


def contact_groups(vehicle) -> list:
    """Contacts drawn as one force arrow: those under the same body (a bogie's wheels, a body resting on its
    contacts directly), front to back; a contact hung on no body is its own group. Case 2: 4 per bogie."""
    top = {}
    for sp in vehicle.springs:
        top.setdefault(sp.bottom, sp.top)
    groups = {}
    for i, c in enumerate(vehicle.contacts):
        groups.setdefault(top.get(c.name, c.name), []).append(i)
    return [np.array(g) for g in groups.values()]


def deck_exaggeration(setup, deflection=None, vehicle=None) -> float:
    """E_d, the deck's factor: nice(1 m / static midspan deflection) (the sag drawn about 1 m), at least the
    vehicle's and track's ``vehicle`` factor (:func:`default_exaggeration`). Case 1: 500; Case 2: 100."""
    d = static_midspan_deflection(setup) if deflection is None else deflection
    E = nice(1.0 / max(d, 1e-9))
    return max(E, vehicle or 0.0)


def default_force_scale(setup, loads=None) -> float:
    """Force per metre of arrow (N/m): the 1-2-5 number nearest the largest static load of one arrow (the sum
    over its :func:`contact_groups`), so the arrows are about 1 m long."""
    P = static_loads(setup) if loads is None else np.asarray(loads)
    groups = [float(np.sum(P[g])) for g in contact_groups(setup.vehicle)] if len(P) else [0.0]
    return nice(max(max(abs(x) for x in groups), 1.0))
