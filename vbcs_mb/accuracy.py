"""How fine a step must be for a run on a rough track to be right: the a-priori rules (a pre-check of the measured error).

Every integrator here is second order, and on a rough track the contact forces carry the
roughness' whole band into the vehicle and the bridge. Measured over the input space
(docs/verification.md; ``python tests/accuracy_table.py``: 1-5 spans, separate or
continuous, 0-5 % damping, sprung mass, quarter car and the paper's train over ISO classes
A-D and a tabulated profile, 20-420 km/h, dt 0.25-2 ms), the midspan displacement RMSD
against the independent modal solution grows as dt^2 and with the roughness amplitude, and
hardly with the speed:

    RMSD <= K s (dt / 1 ms)^2 percent,    s = RMS(r) / 4.0 mm (ISO class A: s = 1, B 2, C 4, D 8),

K per integrator and per kind of vehicle: a vehicle whose highest mode that loads the
track is below 10 Hz (a sprung mass on its suspension: measured K <= 0.11 with central
differences, 0.18 with the others; :data:`COEFF` = that envelope with a margin) excites the
bridge far less than one with an unsprung wheel on a tyre or a bogie on primary springs
(20-31 Hz). For that stiff kind the bridge's modes near the wheels' mode ring with their
forces and accumulate the schemes' small frequency errors, so the error grows with how long
they ring and with the speed (the roughness' share of the temporal band near the wheels'
mode), and the rule is (:func:`rough_factor`, :data:`STIFF`)

    RMSD <= K s (dt / 1 ms)^2 (ring / 1 s) (v / 420 km/h) percent,    ring = min(T, 1 / (z w)),

w the vehicle's loading mode, z the bridge's Rayleigh damping ratio there, T the run's
duration (measured on a quarter car and a one-car train over undamped and 0.5-2 % damped
spans at 80-350 km/h: the damping alone moved the error by 3-18x, the speed by 3-5x
between 80 and 222 km/h; K = the largest measured, 2.1 with central differences and 3.4
with CR and Newmark, times ~1.4). :func:`check_step` refuses, before the first step, a dt
whose bound exceeds the engine's tolerance (0.5 %; 1 % for Exudyn), with the largest step
that holds. Nothing is checked on a smooth track or for moving forces, which do not feel
the roughness (measured: <= 0.22 % at dt = 2 ms). The bound is an envelope: most set-ups
are far inside it (the paper's Case 1: 0.05 % at 1 ms, where it says 0.12 %; the two-axle
vehicle of scenarios/two_axle.toml: 0.056 % at 1 ms, where it says 0.40 %).

On any track, smooth or rough and under any vehicle, :func:`check_step` also refuses a dt
whose phase drift of the bridge's first mode exceeds the tolerance (:func:`bridge_drift`):
the free vibration's share of the response grows with the speed parameter alpha = v / (2 f1 L),
and each scheme's period error (w dt)^2 / 12 accumulates until the vibration dies out, so
the predicted RMSD is DRIFT alpha w1 (w1 dt)^2 / 12 min(T, 1 / (z1 w1)) percent (measured:
five undamped spans at 393 km/h, dt 1.57 ms, 0.57 %; DRIFT is the largest measured ratio, 1.49,
with a margin).

>>> from vbcs_mb.vehicle.presets import PRESETS
>>> t, build = PRESETS["train"]
>>> K, w, body = coefficient(build({k: p.default for k, p in t.items()}), "central_difference")
>>> K, round(w / (2 * np.pi), 1), "bogie" in body   # a bogie bouncing on its four primary springs
(3.0, 31.1, True)
>>> round(max_step(1.0, K * 0.5, 0.5) * 1e3, 3)     # ms, ISO class A, (ring / 1 s) (v / 420 km/h) = 0.5
0.577
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sl

from .errors import StabilityError
from .memo import by_identity

#: K (% per unit s per ms^2) per integrator, for vehicles whose highest track-loading mode is below
#: STIFF_HZ (a sprung mass on its suspension): the largest measured K times ~1.3-1.5
#: (docs/verification.md). Above it (an unsprung wheel on a tyre, a bogie on primary springs) the
#: bound also carries the ring time and the speed (:func:`rough_bound`), K from :data:`STIFF`.
COEFF = {"central_difference": 0.15, "cr": 0.3, "newmark": 0.3, "exudyn": 0.3}
#: K (% per unit s per ms^2 per second of ringing at 420 km/h) for the stiff kind: the largest measured
#: K (2.1 central differences, 3.4 CR and Newmark: a quarter car on two undamped continuous spans at
#: 222 km/h, class C, 0.5 ms) times ~1.4; Exudyn as CR
STIFF = {"central_difference": 3.0, "cr": 4.8, "newmark": 4.8, "exudyn": 4.8}
V_REF = 420.0 / 3.6  # m/s: the top of the input space's speeds
STIFF_HZ = 10.0
DRIFT = 1.6  # the bridge's phase drift: the largest measured RMSD / (alpha w1 (w1 dt)^2 / 12 T) was 1.49
#: % midspan displacement RMSD a step is checked for by default (``run.tolerance = "auto"``): the bounds
#: here are envelopes (most set-ups are 3-10x inside them), so a strict default would refuse right answers
#: (HSLM-A1 at 1 ms: bound 0.59 %, measured < 0.1 %); ``run.tolerance = 0.5`` asks for the paper's 0.5 %
DEFAULT_TOLERANCE = 2.0
TOLERANCE = {"handcoded": DEFAULT_TOLERANCE, "exudyn": DEFAULT_TOLERANCE}
CLASS_A_RMS = 4.0e-3  # m: ISO 8608 class A, G(n0) = 16e-6 m^3 over 0.01-2.83 cycles/m
NET = 0.1  # a mode loads the track if its contact springs' net force is >= 10 % of their summed magnitudes


@by_identity
def loading_mode(vehicle):
    """(w in rad/s, body) of the highest vertical mode on rigid ground that loads the track: its
    contact springs push the same way (a bogie's pitch, whose wheels push against each other, does
    not). (0, None) for a vehicle without springs (moving forces)."""
    from .vehicle.matrices import vehicle_system

    vs = vehicle_system(vehicle)
    vert = [i for i, d in enumerate(vs.dof_names) if not d.endswith(".x")]
    if not vert or not len(vs.spring_k):
        return 0.0, None
    lam, phi = sl.eigh(vs.K[np.ix_(vert, vert)], vs.M[np.ix_(vert, vert)])
    F = vs.spring_k[:, None] * (vs.B[:, vert] @ phi)  # contact spring forces per unit modal coordinate
    loads = np.abs(F.sum(axis=0)) >= NET * np.abs(F).sum(axis=0)
    if not loads.any():
        return 0.0, None
    j = int(np.flatnonzero(loads)[-1])
    body = vs.dof_names[vert[int(np.argmax(np.abs(phi[:, j])))]].rsplit(".", 1)[0]
    return float(np.sqrt(max(lam[j], 0.0))), body


def roughness_scale(profile, track=None) -> float:
    """s = RMS(r) / 4.0 mm, the RMS per metre of the track the vehicle runs on, ``track`` = (x0, x1) m
    (:func:`track_of`): a harmonic profile's sqrt(sum a_k^2 / 2) (stationary: the same on any stretch);
    a table's sqrt(integral of r^2 dx / (x1 - x0)), r linear between its points and 0 beyond them
    (exact: Simpson's rule is exact on the quadratic r^2 of each piece), so rows outside the track, or
    many rows on a short stretch, do not dilute it; any other profile sampled every 5 cm over the
    track. Without ``track``: over the table's own points (x[0], x[-1]), or -100..1000 m. 0 on a smooth track.

    >>> from vbcs_mb.roughness import TabulatedProfile
    >>> bump = TabulatedProfile([0.0, 1.0, 2.0], [0.0, 0.004, 0.0])     # 4 mm over 2 m
    >>> padded = TabulatedProfile([-1e6, -1e6 + 1, 0.0, 1.0, 2.0], [0.0, 0.0, 0.0, 0.004, 0.0])
    >>> round(roughness_scale(bump, (0.0, 2.0)), 4), round(roughness_scale(padded, (0.0, 2.0)), 4)
    (0.5774, 0.5774)
    """
    if hasattr(profile, "amplitudes"):
        rms = np.sqrt(0.5 * np.sum(np.asarray(profile.amplitudes) ** 2))
    elif hasattr(profile, "r") and hasattr(profile, "x"):
        x = np.asarray(profile.x, dtype=float)
        x0, x1 = (x[0], x[-1]) if track is None else (float(track[0]), float(track[1]))
        knots = np.unique(np.concatenate([[x0, x1], x[(x > x0) & (x < x1)]]))
        a, b = knots[:-1], knots[1:]
        ra, rb, rm = profile(a), profile(b), profile(0.5 * (a + b))
        square = np.sum((b - a) * (ra * ra + 4 * rm * rm + rb * rb) / 6.0)  # Simpson, exact per linear piece
        rms = np.sqrt(square / (x1 - x0)) if x1 > x0 else 0.0
    else:
        x0, x1 = (-100.0, 1000.0) if track is None else (float(track[0]), float(track[1]))
        x = np.linspace(x0, x1, int(min(max((x1 - x0) / 0.05, 2), 1e6)) + 1)
        rms = np.sqrt(np.mean(np.asarray(profile(x), dtype=float) ** 2))
    return float(rms / CLASS_A_RMS) if np.isfinite(rms) else 0.0


def track_of(setup) -> tuple:
    """(x0, x1): the stretch of track the contacts run over, m: from the last contact at the start
    (x = -vehicle length) to the front contact at the end (x = speed t_end)."""
    return -setup.vehicle.length, setup.speed * setup.t_end


def coefficient(vehicle, method: str):
    """(K, w, body): the envelope's K for this vehicle and integrator (:data:`COEFF` below STIFF_HZ,
    :data:`STIFF` above), and the mode that chose it."""
    w, body = loading_mode(vehicle)
    return (STIFF if w > 2 * np.pi * STIFF_HZ else COEFF)[method], w, body


def rough_factor(setup, w: float) -> float:
    """The stiff kind's factor on K s (dt / 1 ms)^2: (ring / 1 s) (v / 420 km/h), ring = min(T, 1 / (z w))
    the time the bridge's modes near the vehicle's loading mode w keep ringing (z: the bridge's
    Rayleigh damping ratio at w; T the run's duration), v the speed (the roughness' share of the
    temporal band near w grows with it). 1 below STIFF_HZ."""
    if w <= 2 * np.pi * STIFF_HZ:
        return 1.0
    a0, a1 = setup.bridge.rayleigh()
    z = 0.5 * (a0 / w + a1 * w)
    ring = min(setup.t_end, 1.0 / (z * w)) if z > 0 else setup.t_end
    return ring * setup.v_max / V_REF


def max_step(s: float, K: float, tolerance: float) -> float:
    """The largest dt (s) whose bound K s (dt / 1 ms)^2 is within ``tolerance`` (%); inf for s = 0."""
    return float(np.sqrt(tolerance / (K * s)) * 1e-3) if K * s > 0 else np.inf


def bridge_drift(setup) -> float:
    """Predicted midspan RMSD (%) from the phase drift of the bridge's first mode (any track):
    DRIFT alpha w1 (w1 dt)^2 / 12 min(T, 1 / (z1 w1)), alpha = v / (2 f1 L) the speed parameter
    (the free vibration's share of the response grows with it), T the run's duration, z1 the
    first mode's damping ratio (the drift stops accumulating once the free vibration has died out)."""
    b = setup.bridge
    f1 = b.frequency(1)
    w1, alpha = 2 * np.pi * f1, setup.v_max / (2 * f1 * b.span_length)
    a0, a1 = b.rayleigh()
    z1 = 0.5 * (a0 / w1 + a1 * w1)
    ring = min(setup.t_end, 1.0 / (z1 * w1)) if z1 > 0 else setup.t_end
    return 100.0 * DRIFT * alpha * w1 * (w1 * setup.dt) ** 2 / 12.0 * ring


def drift_cap(setup) -> float:
    """The most a phase drift can cost (%): the free vibration (share ~alpha of the response) fully
    out of phase, 2 alpha, times DRIFT. A slow crossing has almost no free vibration to drift."""
    b = setup.bridge
    return 100.0 * DRIFT * 2.0 * setup.v_max / (2 * b.frequency(1) * b.span_length)


#: with verification on (``run.verify``), the rules only catch hopeless steps: a step above SLACK x the
#: rules' limit (a predicted error SLACK^2 = 9x the tolerance; the rules are envelopes 3-10x above the
#: measured errors) is not started; below it the verification measures the error (docs/verification.md)
SLACK = 3.0


def floor3(x: float) -> float:
    """x rounded down to 3 significant digits (an advised step that holds, never one just above it).

    >>> floor3(0.0009689), floor3(2.5e-4), floor3(1e-3)
    (0.000968, 0.00025, 0.001)
    """
    if not 0 < x < np.inf:
        return x
    e = int(np.floor(np.log10(x))) - 2
    m = np.floor(round(x / 10.0**e, 6))
    return float(f"{m:.0f}e{e}")  # the decimal number itself (1.06e-3, not 0.0010600000000000002)


def limits(setup, engine: str, method: str) -> dict:
    """{rule: (largest dt in s, what it says)} of every a-priori rule for this set-up; inf where a rule
    cannot refuse (a smooth track, a drift that can never exceed the tolerance)."""
    tol = setup.tolerance if setup.tolerance is not None else TOLERANCE[engine]
    model, cap = bridge_drift(setup), drift_cap(setup)
    out = {"drift": (setup.dt * np.sqrt(tol / model) if cap > tol and model > 0 else np.inf,
                     f"the first mode's free vibration drifts in phase by a predicted {min(model, cap):.2g} %")}
    K, w, body = coefficient(setup.vehicle, method)
    if w <= 0:  # moving forces: the roughness does not load the bridge
        return out
    s, F = roughness_scale(setup.profile, track_of(setup)), rough_factor(setup, w)
    # never below the sprung-mass envelope: a stiff vehicle excites the bridge at least as much (found by
    # the input-space table: CR, a 3-car train at 38 km/h on 3.9 % damped spans, class C, 1.57 ms: 0.61 %)
    KF = max(K * F, COEFF[method])
    rule = f"{K:g} s (dt / 1 ms)^2 %" if F == 1.0 else \
        f"{COEFF[method]:g} s (dt / 1 ms)^2 % (the sprung-mass floor)" if KF > K * F else \
        f"{K:g} s (dt / 1 ms)^2 (ring / 1 s) (v / 420 km/h) % = {K * F:.3g} s (dt / 1 ms)^2 % here"
    out["roughness"] = (max_step(s, KF, tol), f"the roughness (RMS {s * CLASS_A_RMS * 1e3:.1f} mm, s = {s:.2f}) "
                        f"with this vehicle ({body}: {w / (2 * np.pi):.0f} Hz; measured RMSD <= {rule})")
    return out


def check_step(setup, engine: str, method: str) -> float:
    """Refuse a dt too coarse for the engine's tolerance by any rule (:func:`limits`); with verification
    on (the runs of a verified run: ``setup.verify == "level"``) only a dt above SLACK x the rules' limit. The error's
    ``advised`` is the largest step that satisfies every rule at once, rounded down. Returns the
    roughness rule's limit (s)."""
    tol = setup.tolerance if setup.tolerance is not None else TOLERANCE[engine]
    rules = limits(setup, engine, method)
    slack = SLACK if getattr(setup, "verify", "off") == "level" else 1.0  # a verified run's runs (verified.py)
    name = min(rules, key=lambda k: rules[k][0])
    limit, why = rules[name]
    if setup.dt > slack * limit:
        advised = floor3(slack * limit)
        err = StabilityError(
            f"{setup.dt:g} s is too coarse for a {tol:g} % accurate run: {why} (docs/verification.md); "
            f"use dt <= {advised:.3g} s (every rule holds there; or accept more: run.tolerance)")
        err.advised = advised
        raise err
    return rules.get("roughness", (np.inf, ""))[0]
