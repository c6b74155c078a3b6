"""Engineering quantities of a crossing: quasi-static crawl, DAF, filtered deck acceleration.

The quasi-static midspan deflection is a static crawl: the vehicle's static contact
loads placed at their positions at each time and solved on the beam FE model, never
assumed. For one force P on one span its peak is P L^3 / (48 EI):

>>> from vbcs_mb.bridge.spec import BridgeSpec
>>> from vbcs_mb.vehicle.presets import PRESETS
>>> t, build = PRESETS["moving_force"]
>>> v = build({k: p.default for k, p in t.items()})
>>> b = BridgeSpec(1, 25.0, 2303.0, 8.323e9)
>>> w = quasi_static_midspan(v, b, 27.0, np.linspace(0, 25 / 27.0, 101))
>>> round(float(-w.min()) * 1e3, 3)  # mm
2.206
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.linalg as sl

from .bridge.fe import assemble
from .filters import butter_sos, sosfiltfilt
from .memo import by_identity
from .vehicle.matrices import vehicle_system


def quasi_static_midspan(vehicle, bridge, speed, t, motion=None) -> np.ndarray:
    """Static midspan deflections (len(t), spans) in m (up) under the vehicle's static loads, the front
    contact at ``speed t`` (m/s, s) or at ``motion.position(t)`` (a :class:`~vbcs_mb.motion.Motion`).

    By Maxwell's reciprocity (K symmetric) the midspan deflection under a unit load at x is the
    deflection at x under a unit load at midspan, ``N(x) G`` with ``G = K^-1 I_mid^T``: one
    solve per span, then the contacts' loads times that influence line at their positions."""
    beam, G = assemble(bridge), midspan_influence(bridge)
    P = vehicle_system(vehicle).static_loads
    from .engines import jit
    from .engines.coupling import influence_sum

    out = np.zeros((len(t), G.shape[1]))
    geo = np.array([bridge.pitch, bridge.span_length, bridge.elements_per_span, bridge.spans, beam.h])
    t = np.asarray(t, dtype=float)
    s = float(speed) * t if motion is None else motion.position(t)
    jit.impl(influence_sum)(np.array([c.x for c in vehicle.contacts], dtype=float),
                  np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(P, dtype=float), G,
                  np.ascontiguousarray(beam.elem_dofs, dtype=np.int64), geo, out)
    return out


@by_identity
def midspan_influence(bridge) -> np.ndarray:
    """G = K^-1 I_mid^T (m/N, (n + 1, spans)): each midspan's deflection under a unit load at every free DOF
    (Maxwell), row n a removed (support) DOF, 0. One banded Cholesky of K, its band read off the sparse K's
    diagonals (:func:`~vbcs_mb.engines.banded.band`: the values a dense copy's would hold); remembered per bridge
    (a sweep's runs share it), so not to be changed (not made read-only, which numba would type, and compile,
    apart)."""
    from .engines.banded import band

    beam = assemble(bridge)
    G = sl.cho_solve_banded((sl.cholesky_banded(band(beam.K).ab, lower=True), True),
                            beam.interpolation(bridge.midspans()).toarray().T)
    G = np.ascontiguousarray(np.vstack([G, np.zeros((1, G.shape[1]))]))
    return G


def lowpass(x, dt, fc=30.0, order=4) -> np.ndarray:
    """Zero-phase Butterworth low-pass (EN 1990 A2 deck acceleration: 30 Hz)."""
    if fc >= 0.5 / dt or len(x) <= 3 * (order + 1):  # the filter needs more than its 3 (order + 1) padding
        return np.asarray(x)
    return sosfiltfilt(_design(order, fc, 1.0 / dt), x)  # scipy.signal's butter + sosfiltfilt


@functools.lru_cache(maxsize=16)
def _design(order, fc, fs):
    """butter_sos, designed once per (order, fc, fs): a verification filters ~100 channels a run at one step
    (shared: not to be changed; not made read-only, which numba would type, and compile, apart)."""
    return butter_sos(order, fc, fs)


def settle_time(fc=30.0) -> float:
    """Time (s) within which the zero-phase 4th-order Butterworth's response to an impulse
    falls below 1e-3 of its peak, on either side: 0.084 s at 30 Hz (2.5 / fc), taken as 3 / fc."""
    return 3.0 / fc


def deck_acceleration_peak(acc, dt, fc=30.0, stride=1) -> tuple[float | None, int | None]:
    """max |low-passed deck acceleration| that no filter edge can set, and its sample index.

    ``stride``: the record is reported every stride-th sample (a verified run's finest run on the output grid):
    it is low-passed on its own grid (step dt) before it is sampled, since the top modes of a finer run, sampled
    on the coarser grid, alias below 30 Hz (Exudyn's undamped Case 1 at 0.125 ms sampled every 1 ms: its 30 Hz
    band moved by 7 % against the run at 0.25 ms; low-passed first, by 0.008 %).

    The record starts at rest (bridge undeformed, first contact at the support), so the
    acceleration before t = 0 is exactly zero: the record is padded with ``settle_time``
    of zeros in front, which makes the start transient-free. Its end is not at rest (the
    deck still vibrates when the record stops), so the last ``settle_time(fc)`` of the
    record, where the backward pass of the zero-phase filter would start from the cut, is
    excluded from the maximum. ``run.t_end = "auto"`` adds a free-vibration tail longer than
    that after the last contact leaves the bridge, so the whole crossing is inside the
    window (README: engineering outputs). Returns (None, None) if the record is shorter
    than the excluded window.

    >>> t = np.arange(0, 2.0, 1e-3)
    >>> a = np.sin(2 * np.pi * 5 * t)                  # 5 Hz: passes the 30 Hz filter unchanged
    >>> peak, k = deck_acceleration_peak(a, 1e-3)
    >>> round(peak, 4), k <= len(t) - 100
    (1.0, True)
    """
    y = np.abs(lowpass_from_rest(acc, dt, fc))[::stride]
    if not len(y):
        return None, None
    k = int(np.argmax(y))
    return float(y[k]), k


def lowpass_from_rest(x, dt, fc=30.0) -> np.ndarray:
    """The zero-phase low-pass of a record that starts at rest, over the part no filter edge
    touches: padded with ``settle_time`` of zeros in front, its last ``settle_time`` dropped
    (shorter than the record by that many samples; empty if the record is shorter)."""
    x = np.asarray(x, dtype=float)
    m = int(np.ceil(settle_time(fc) / dt))
    if len(x) <= m:
        return np.zeros(0)
    return lowpass(np.concatenate([np.zeros(m), x]), dt, fc)[m:len(x)]


def free_vibration_tail(bridge, fc=30.0) -> float:
    """Seconds to run on after the last contact leaves the bridge (``run.tail = "auto"``): one
    period of the first mode, so the free vibration's first peak is in the record, plus the
    filter's settle time, which :func:`deck_acceleration_peak` excludes at the end.

    >>> from vbcs_mb.bridge.spec import BridgeSpec
    >>> round(float(free_vibration_tail(BridgeSpec(1, 25.0, 2303.0, 8.323e9))), 3)   # 1 / 4.778 Hz + 0.1 s
    0.309
    """
    return 1.0 / bridge.frequency(1) + settle_time(fc)


def summarize(setup, data: dict, flights=None, deck=None, fine=None) -> dict:
    """Peaks, DAF, filtered deck acceleration, contact-force extremes and the wheels' contact
    (:func:`vbcs_mb.wheels.wheel_fields`, with the engine's flight log ``flights``) of a run; a
    ``"warnings"`` list when the wheels' contact makes the result unphysical. ``deck``: {span: the 30 Hz deck
    acceleration's peak} when computed on a finer grid than ``data``'s (:func:`deck_acceleration_peak`'s
    ``stride``); ``fine``: (rows, step, stride) of that finer run, whose stations' 30 Hz bands are low-passed on
    its own grid (:func:`station_fields`)."""
    from .wheels import wheel_fields

    t = data["t"]
    spans = setup.bridge.spans
    qs = quasi_static_midspan(setup.vehicle, setup.bridge, setup.speed, t, setup.motion)
    peaks = {n: float(np.max(np.abs(x))) for n, x in data.items() if n != "t" and not n.startswith("contact")}
    daf = {}
    for j in range(spans):
        q = np.max(np.abs(qs[:, j]))
        daf[f"span{j + 1}"] = float(peaks[f"span{j + 1}.mid.disp"] / q) if q > 0 else None
    acc = deck or {f"span{j}": deck_acceleration_peak(data[f"span{j}.mid.acc"], setup.dt)[0]
                   for j in range(1, spans + 1)}
    static = vehicle_system(setup.vehicle).static_loads
    forces = np.array([data[f"{c.name}.force"] for c in setup.vehicle.contacts])
    loaded = static > 0
    ratio = float(np.min(forces[loaded].min(axis=1) / static[loaded])) if loaded.any() else None
    wheels, warnings = wheel_fields(setup, data, static, flights)
    out = {**engineering(peaks, {f"span{j + 1}": float(np.max(np.abs(qs[:, j]))) for j in range(spans)}, daf, acc,
                         float(forces.min()), float(forces.max()), ratio), **wheels}
    if setup.stations:
        out["stations"] = station_fields(setup, data, fine)
    return {**out, "warnings": warnings} if warnings else out


def station_fields(setup, data: dict, fine=None) -> dict:
    """{station: extremes} of ``output.stations`` (docs/stations.md): displacement (m, up), the unfiltered and
    the 30 Hz (EN 1990, edge-free) acceleration peaks (m/s^2), the moment's sagging maximum and hogging
    minimum (N m), the extremes of the reaction low-passed at 30 Hz (N, up, the traffic's share; from its
    first value, as the contact forces' in the verification) and its dead-load share (N).

    ``fine``: (rows, h, stride) of a run on a finer grid than ``data``'s (a verified run's finest): the 30 Hz
    bands are low-passed on that grid and then sampled every stride-th value, as the verification compares
    them (sampled first, a finer run's top modes alias into the band); the raw extremes are ``data``'s."""
    from .bridge.stations import dead_load_reactions

    rows, h, stride = fine if fine is not None else (data, setup.dt, 1)
    out = {}
    for st in setup.stations:
        n, d = st.name, {}
        if f"{n}.disp" in data:
            w, a = data[f"{n}.disp"], data[f"{n}.acc"]
            d.update(disp_min=float(w.min()), disp_max=float(w.max()), acc_peak=float(np.max(np.abs(a))),
                     acc_30hz_peak=deck_acceleration_peak(rows[f"{n}.acc"], h, stride=stride)[0])
        if f"{n}.M" in data:
            d.update(M_max=float(data[f"{n}.M"].max()), M_min=float(data[f"{n}.M"].min()))
        if f"{n}.R" in data:  # 30 Hz: the raw reaction reads the shear, where a full FE's top modes ring
            r = lowpass_from_start(rows[f"{n}.R"], h)[::stride]
            d.update(R_30hz_max=float(r.max()), R_30hz_min=float(r.min()),
                     R_dead_load=float(dead_load_reactions(setup.bridge)[st.support]))
        out[n] = d
    return out


def lowpass_from_start(x, dt, fc=30.0) -> np.ndarray:
    """The zero-phase low-pass of a record held at its first value before it (a force that starts loaded)."""
    m = int(np.ceil(settle_time(fc) / dt))
    return lowpass(np.concatenate([np.full(m, x[0]), x]), dt, fc)[m:]


def engineering(peaks, quasi_static_peak, daf, acc, force_min, force_max, ratio) -> dict:
    """The summary's engineering fields (one schema for runs and the sweep's fast path): the per-span
    ``daf`` and ``acc`` ({span: value or None}) with their maxima over the spans."""
    return {
        "peaks": peaks,
        "quasi_static_peak": quasi_static_peak,
        "dynamic_amplification": daf,
        "daf": max((d for d in daf.values() if d is not None), default=None),
        "max_deck_acceleration_30hz": max((a for a in acc.values() if a is not None), default=None),
        "deck_acceleration_30hz": acc,
        "contact_force_min": force_min,
        "contact_force_max": force_max,
        "min_contact_force_ratio": ratio,
    }


def static_loads(setup) -> np.ndarray:
    """Static contact loads (N, pressing down) of the setup's vehicle alone."""
    return np.asarray(vehicle_system(setup.vehicle).static_loads, dtype=float)


def static_midspan_deflection(setup, loads=None) -> float:
    """Largest static midspan deflection (m, a magnitude) of one simply supported span under the vehicle's static loads.

    Influence line of the midspan deflection of a span L for a load P at a (0 <= a <= L/2):
    P a (3 L^2 - 4 a^2) / (48 EI); the vehicle is slid over the span in 401 positions.
    Case 1 (one 56.4 kN load): P L^3 / 48 EI = 2.21 mm.
    """
    b = setup.bridge
    L, P = b.span_length, static_loads(setup) if loads is None else loads
    x = np.array([c.x for c in setup.vehicle.contacts])
    a = np.linspace(0.0, L + setup.vehicle.length, 401)[:, None] + x  # (positions, contacts)
    a = np.where((a >= 0) & (a <= L), np.minimum(a, L - a), -1.0)
    return float(np.where(a >= 0, P * a * (3 * L**2 - 4 * a**2) / (48 * b.EI), 0.0).sum(1).max())
