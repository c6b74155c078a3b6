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
  acceleration's 30 Hz or the vehicle's highest track-loading mode on rigid ground.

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

SHARE_OF_TOLERANCE = 0.1 / 100.0  # a tenth of run.tolerance (%)
BAND = 1.25
FILTER_HZ = 30.0


def share(setup) -> float:
    from ..accuracy import DEFAULT_TOLERANCE

    tol = setup.tolerance if setup.tolerance is not None else DEFAULT_TOLERANCE
    return SHARE_OF_TOLERANCE * tol


def cutoff(modal_cutoff_hz, setup) -> float:
    """The cut-off (Hz) for a ``modal_cutoff_hz`` setting: "auto" is :func:`needed_hz`."""
    return needed_hz(setup) if modal_cutoff_hz == "auto" else float(modal_cutoff_hz)


def needed_hz(setup) -> float:
    """The "auto" cut-off (Hz): the static rule's highest kept mode or the dynamic band, whichever is higher."""
    from ..accuracy import loading_mode

    w, _ = loading_mode(setup.vehicle)
    band = BAND * max(FILTER_HZ, w / (2 * np.pi))
    return max(static_hz(setup.bridge, share(setup)), band) * (1 + 1e-9)


def static_hz(bridge, tail: float) -> float:
    """Frequency (Hz) of the highest mode that carries more than ``tail`` of the static midspan deflection."""
    from ..bridge.fe import assemble

    beam = assemble(bridge)
    M, K = beam.M.toarray(), beam.K.toarray()
    xs = np.concatenate([np.linspace(a, a + bridge.span_length, 4 * bridge.elements_per_span + 1)
                         for a in bridge.span_starts()])
    I, Imid = beam.interpolation(xs).toarray()[:, :beam.n], beam.interpolation(bridge.midspans()).toarray()[:, :beam.n]
    top = 0.0
    for d in blocks(beam):
        Kd, Md = np.ascontiguousarray(K[np.ix_(d, d)]), np.ascontiguousarray(M[np.ix_(d, d)])
        lam, phi = _span_modes(Kd.tobytes(), Md.tobytes(), len(d))
        psi, pm = I[:, d] @ phi, Imid[:, d] @ phi  # (positions, modes), (midspans, modes)
        on = np.abs(Imid[:, d]).sum(axis=1) > 0  # the midspans in this block
        pm = pm[on]
        lam = np.maximum(lam, 1e-300)
        c = np.abs(pm).max(axis=0) * np.abs(psi).max(axis=0) / lam  # each mode's largest contribution
        G = np.abs((pm / lam) @ psi.T).max()  # the largest static midspan deflection under a unit load
        big = np.flatnonzero(c > tail * G)
        n = int(big[-1]) if big.size else 0  # the highest mode that carries more than the share
        top = max(top, math.sqrt(lam[n]) / (2 * np.pi))
    return top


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
