"""Which of the bridge's modes a run keeps: ``handcoded.modal_cutoff_hz = "auto"``.

The cut-off depends on the set-up, never on the step (a step-dependent cut-off changes the
model as the step is refined, and dropped the third mode of stiff spans at coarse steps):
every mode is kept up to the highest of

- the static rule: every mode that carries more than ``share`` of the static midspan
  deflection, ``share = SHARE_OF_TOLERANCE run.tolerance`` (a tenth of the tolerance: 2e-3 at
  the default 2 %, 5e-4 at 0.5 %). Mode n of a span contributes phi_n(mid) phi_n(x) / w_n^2 to
  the midspan deflection under a unit load at x; its share is the largest over x and the
  spans' midspans, against the largest static deflection (all FE modes summed);
- the dynamic band: BAND x the highest frequency the run must carry, the EN 1990 deck
  acceleration's 30 Hz or the vehicle's highest track-loading mode on rigid ground;
- the contact rule (:func:`contact_hz`): the modes dropped may not detune a wheel's bounce on
  the bridge's point flexibility by more than 0.05 rad over the time it remembers its phase.

A simply supported span's odd mode n carries ~1 / n^4 (the even ones nothing at midspan): at
2 % the first three modes are kept (the fifth carries 1.6e-3), 43 Hz for the paper's 25 m
spans; at 0.5 % six (172 Hz). What the dropped modes carry is modelling error, which step
refinement cannot see (docs/verification.md). Central differences still need
w dt < 2 on every kept mode: a step above that is refused with the step that holds
(:meth:`~vbcs_mb.engines.handcoded.HandcodedEngine._check_central_difference`), and the
verified run (:mod:`vbcs_mb.verified`) starts at a step that holds.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import scipy.linalg as sl

from ..memo import by_identity

SHARE_OF_TOLERANCE = 0.1 / 100.0  # a tenth of run.tolerance (%)
BAND = 1.25
FILTER_HZ = 30.0
PHASE = 0.05  # rad: the contact rule's budget for a wheel's bounce over the run


def share(setup) -> float:
    from ..accuracy import DEFAULT_TOLERANCE

    tol = setup.tolerance if setup.tolerance is not None else DEFAULT_TOLERANCE
    return SHARE_OF_TOLERANCE * tol


def cutoff(modal_cutoff_hz, setup) -> float:
    """The cut-off (Hz) for a ``modal_cutoff_hz`` setting: "auto" is :func:`needed_hz`."""
    return needed_hz(setup) if modal_cutoff_hz == "auto" else float(modal_cutoff_hz)


def needed_hz(setup) -> float:
    """The "auto" cut-off (Hz): the static rule's highest kept mode or the dynamic band, whichever is higher."""
    return _needed_hz(setup.vehicle, setup.bridge, share(setup), setup.t_end)


@by_identity
def _needed_hz(vehicle, bridge, tail, t_end) -> float:  # once per set-up, not per build (a verified run's steps)
    from ..accuracy import loading_mode

    w, _ = loading_mode(vehicle)
    band = BAND * max(FILTER_HZ, w / (2 * np.pi))
    return max(static_hz(bridge, tail), band, _contact_hz(vehicle, bridge, t_end, PHASE)) * (1 + 1e-9)


def contact_hz(setup, phase: float = PHASE) -> float:
    """The contact rule's cut-off (Hz): the dropped modes' flexibility under a wheel may not detune its bounce.

    A contact whose springs (k, N/m in all) bounce at w (rad/s, the track held:
    :func:`~vbcs_mb.vehicle.matrices.contact_frequencies`) stands on the bridge's point flexibility
    d(x) = sum_n psi_n(x)^2 / w_n^2 (m/N, mass-normalised modes) in series: it bounces at
    ~w / sqrt(1 + k d). The modes dropped above mode N carry d_N(x) of it, and dropping them
    raises that frequency by ~k d_N / (2 (1 + k d)); over the time T the bounce remembers its
    phase (the run's t_end, or 1 / (zeta w) for a damped bounce, zeta = sum c b^2 / (2 w)) it
    drifts by w T k d_N / (2 (1 + k d)^1.5) rad. Every mode is kept up to the first N whose drift, at
    the worst position and contact, is under ``phase`` (0.05 rad, the budget of
    :func:`~vbcs_mb.vehicle.matrices.suggested_dt` for the step's own drift). A stiff wheel on a
    soft span needs more modes than the static rule's (the two-axle car's 1e8 N/m wheels, 46 Hz,
    zeta 0.03, on Case 1's span: 6, to 173 Hz, where the static rule keeps 3, to 43 Hz, and the
    dynamic band 58 Hz: with those the contact forces were 16 % off Exudyn's, with 6 2.1 %); soft
    suspensions need none beyond the other rules (Case 1, Case 2 and the two-axle car's defaults:
    43 Hz, unchanged).
    """
    return _contact_hz(setup.vehicle, setup.bridge, setup.t_end, phase)


@by_identity
def _contact_hz(vehicle, bridge, t_end, phase) -> float:
    from ..vehicle.matrices import contact_frequencies, spring_mobility, vehicle_system

    vs = vehicle_system(vehicle)
    if not len(vs.spring_k):
        return 0.0
    nc = len(vehicle.contacts)
    k = np.bincount(vs.spring_contact, vs.spring_k, minlength=nc)
    w = 2 * np.pi * np.array(list(contact_frequencies(vehicle).values()))
    z = np.bincount(vs.spring_contact, vs.spring_c * spring_mobility(vs), minlength=nc) / (2 * np.maximum(w, 1e-300))
    k, w, z = k[k > 0], w[k > 0], z[k > 0]
    memory = np.minimum(t_end, 1.0 / np.maximum(z * w, 1e-300))  # s: how long a bounce remembers its phase
    top = 0.0
    for lam, psi, _ in _shapes(bridge):
        flex = psi**2 / np.maximum(lam, 1e-300)  # (positions, modes): each mode's point flexibility
        tail = np.cumsum(flex[:, ::-1], axis=1)[:, ::-1]  # tail[:, n]: the modes from n on
        total = tail[:, 0]
        drift = _drift(w * memory * k, k, tail, total)
        over = np.flatnonzero(drift > phase)  # dropping mode n on would drift more than the budget
        if over.size:
            top = max(top, math.sqrt(lam[int(over[-1])]) / (2 * np.pi))
    return top


def _drift(a, k, tail, total):
    """drift[n] = max over positions p and contacts c of a_c tail[p, n] / (2 (1 + k_c total_p)^1.5) (rad): the
    bounce's phase drift with the modes from n on dropped (:func:`contact_hz`), ``a = w T k`` per contact.
    The tails are >= 0, so the largest over contacts is taken first, once per position, of the factor
    that does not depend on n: O(positions x (contacts + modes)), not their product (2.2 s a Case 2
    build when it was formed for each n)."""
    g = np.max(a[None, :] / (2 * (1 + k[None, :] * total[:, None]) ** 1.5), axis=1)  # (positions,)
    return np.max(tail * g[:, None], axis=0)


@by_identity
def static_hz(bridge, tail: float) -> float:
    """Frequency (Hz) of the highest mode that carries more than ``tail`` of the static midspan deflection."""
    top = 0.0
    for lam, psi, pm in _shapes(bridge):
        lam = np.maximum(lam, 1e-300)
        c = np.abs(pm).max(axis=0) * np.abs(psi).max(axis=0) / lam  # each mode's largest contribution
        G = np.abs((pm / lam) @ psi.T).max()  # the largest static midspan deflection under a unit load
        big = np.flatnonzero(c > tail * G)
        n = int(big[-1]) if big.size else 0  # the highest mode that carries more than the share
        top = max(top, math.sqrt(lam[n]) / (2 * np.pi))
    return top


@by_identity
def _shapes(bridge) -> list:
    """Per independent block of the bridge (:func:`blocks`): its modes' eigenvalues lam (1/s^2) and their shapes
    (mass-normalised) at the track positions on it (4 per element, the supports included: psi, (positions,
    modes)) and at the midspans on it (pm, (midspans, modes)): what the static and the contact rule read.
    A position off the block has no shape of its modes (a separate span): its rows, all zero, are left out
    (the rules take maxima of non-negative terms over positions), and the products are sparse (4 shape
    functions a position), not dense over every DOF (Case 2: 1005 x 500, 5 times)."""
    from ..bridge.fe import assemble

    beam = assemble(bridge)
    xs = np.concatenate([np.linspace(a, a + bridge.span_length, 4 * bridge.elements_per_span + 1)
                         for a in bridge.span_starts()])
    I, Imid = beam.interpolation(xs), beam.interpolation(bridge.midspans())
    out = []
    for d in blocks(beam):
        Kd, Md, Jd = _block(beam, I, Imid, d)
        lam, phi = _span_modes(Kd.tobytes(), Md.tobytes(), len(d))
        shapes = []
        for J in Jd:
            on = np.flatnonzero(np.diff(J.indptr))  # the positions on this block
            shapes.append(np.asarray(J[on] @ phi))
        out.append((lam, *shapes))
    return out


def _block(beam, I, Imid, d):
    """Block ``d`` (free DOFs) of the bridge: its dense K and M and the interpolation rows' columns of it (CSR:
    each row's entries in column order, the stored zeros kept). A block of consecutive DOFs (a separate span)
    is sliced out of the sparse matrices; the same entries, in the same order, as a dense K or M indexed by
    ``np.ix_(d, d)`` and ``I.tocsc()[:, d].tocsr()`` (``tests/test_startup.py``), at a fraction of the cost
    (Case 2: ~12 ms of its 5 spans, two 500 x 500 dense copies among it)."""
    if len(d) and d[-1] - d[0] + 1 == len(d):
        a, b = int(d[0]), int(d[-1]) + 1
        J = [X[:, a:b] for X in (I, Imid)]
        return beam.K[a:b, a:b].toarray(), beam.M[a:b, a:b].toarray(), [X if X.has_sorted_indices else X.sorted_indices()
                                                                          for X in J]
    K, M = beam.K.toarray(), beam.M.toarray()
    return (np.ascontiguousarray(K[np.ix_(d, d)]), np.ascontiguousarray(M[np.ix_(d, d)]),
            [X.tocsc()[:, d].tocsr() for X in (I, Imid)])


def blocks(beam) -> list:
    """The bridge's independent blocks of free FE DOFs: each separate span, or the whole continuous beam."""
    s, ed = beam.spec, beam.elem_dofs
    if s.continuous:
        return [np.arange(beam.n)]
    ne = s.elements_per_span
    return [np.unique(ed[j * ne: (j + 1) * ne][ed[j * ne: (j + 1) * ne] < beam.n]) for j in range(s.spans)]


@functools.lru_cache(maxsize=64)
def _span_modes(K: bytes, M: bytes, n: int):
    """eigh(K, M) of one block of the bridge, by its matrices' bytes: the same span is solved once
    per process (Case 2's five spans are one; a sweep's runs share them), exactly as without it."""
    lam, phi = sl.eigh(np.frombuffer(K).reshape(n, n), np.frombuffer(M).reshape(n, n))
    lam.flags.writeable = phi.flags.writeable = False
    return lam, phi



def estimate_modes(bridge, tail: float, cut: float | None = None) -> float:
    """Modes per span a cut-off keeps, counted without building (simply supported: f_n = n^2 f_1; the
    static rule keeps n^4 < 1 / tail), for the resource estimate."""
    f1 = float(bridge.frequency(1))
    if cut is not None:
        return math.sqrt(cut / f1) + 1.0 if f1 > 0 else math.inf
    n = (1.0 / max(tail, 1e-300)) ** 0.25 + 2.0
    return max(n, math.sqrt(BAND * 40.0 / f1) + 1.0 if f1 > 0 else math.inf)
