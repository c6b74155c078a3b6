"""Output stations on the bridge: where (``output.stations``), what each reports, and the FE operators.

A station is written as

- ``"span{j}@{f}"``: span j (from 1) at the fraction f of its length, 0 < f < 1 (``"span1@0.25"``);
- ``"span{j}@{a}m"``: span j at a metres from its start, 0 < a < L (``"span2@6.25m"``);
- ``"support{k}"``: the k-th support line from the entry, k = 1 .. spans + 1 (separate spans: the
  pier between spans j and j + 1 carries both spans' bearings, and its reaction is their sum).

Channels, after the midspan ones (:func:`channels`): a span station has ``{name}.disp`` (m, up),
``.vel`` (m/s), ``.acc`` (m/s^2) and ``.M``, the bending moment (N m, sagging positive) recovered
from the FE curvature, ``M = EI w''`` at the station (at a node: the mean of the two elements'
curvatures); a support has ``{name}.R``, its vertical reaction on the beam (N, up positive), and over
an interior support of a continuous beam ``{name}.M`` too (hogging: negative). Neither engine carries
gravity on the bridge: every channel is measured from the bridge's dead-load state, so ``R`` is the
traffic's share (dynamic, vehicle weight included); :func:`dead_load_reactions` gives the self-weight
share to add.

The FE reaction is the support row of the unreduced equations, ``R_s = K_s u + C_s v + M_s a - f_s``
(``f_s``: the contact forces' consistent share at the support's deflection DOF), exact for statics.

>>> from vbcs_mb.bridge.spec import BridgeSpec
>>> b = BridgeSpec(2, 20.0, 1000.0, 1e9, elements_per_span=10, continuous=True)
>>> [(s.name, s.span, s.x, s.support) for s in parse(["span1@0.25", "span2@5m", "support2"], b)]
[('span1@0.25', 0, 5.0, -1), ('span2@5m', 1, 25.0, -1), ('support2', -1, 20.0, 1)]
>>> channels(parse(["span1@0.25", "support2"], b), b)
['span1@0.25.disp', 'span1@0.25.vel', 'span1@0.25.acc', 'span1@0.25.M', 'support2.R', 'support2.M']
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .geometry import k_e, locate, m_e

FORM = '"span{j}@{fraction}", "span{j}@{metres}m" or "support{k}"'
_SPAN = re.compile(r"span(\d+)@([0-9.eE+-]+)(m?)$")
_SUPPORT = re.compile(r"support(\d+)$")


@dataclass(frozen=True)
class Station:
    """``name`` as written; ``span`` (from 0, -1 for a support), ``x`` (track position, m), ``support``
    (support line from 0, -1 for a span station)."""

    name: str
    span: int
    x: float
    support: int = -1


def parse(items, bridge) -> tuple:
    """Stations of ``output.stations`` on ``bridge``; a ValueError says what was expected."""
    out, seen = [], set()
    for item in items:
        m, s = _SPAN.match(item), _SUPPORT.match(item)
        if s:
            k = int(s.group(1))
            if not 1 <= k <= bridge.spans + 1:
                raise ValueError(f"expected a support from 1 to {bridge.spans + 1}, got {item!r}")
            x = support_lines(bridge)[k - 1]
            st = Station(item, -1, float(x), k - 1)
        elif m:
            j, L = int(m.group(1)), bridge.span_length
            try:
                a = float(m.group(2))
            except ValueError:
                raise ValueError(f"expected {FORM}, got {item!r}") from None
            a = a if m.group(3) else a * L
            if not 1 <= j <= bridge.spans:
                raise ValueError(f"expected a span from 1 to {bridge.spans}, got {item!r}")
            if not 0 < a < L:
                raise ValueError(f"expected a position inside the span (0 < fraction < 1, 0 < metres < {L:g}; "
                                 f"a support is \"support{{k}}\"), got {item!r}")
            st = Station(item, j - 1, float(bridge.span_starts()[j - 1] + a))
        else:
            raise ValueError(f"expected {FORM}, got {item!r}")
        if st.name in seen:
            raise ValueError(f"expected each station once, got {item!r} twice")
        seen.add(st.name)
        out.append(st)
    return tuple(out)


def support_lines(bridge) -> np.ndarray:
    """Track positions (m) of the support lines: the entry, each pier, the exit (spans + 1 values;
    a pier between separate spans is placed at the first span's end)."""
    return np.append(bridge.span_starts(), bridge.length)


def has_moment(st: Station, bridge) -> bool:
    """A span station always; a support only over an interior support of a continuous beam."""
    return st.support < 0 or (bridge.continuous and 0 < st.support < bridge.spans)


def channels(stations, bridge) -> list:
    """The stations' channel names, in file order."""
    out = []
    for st in stations:
        if st.support < 0:
            out += [f"{st.name}.{q}" for q in ("disp", "vel", "acc", "M")]
        else:
            out += [f"{st.name}.R"] + ([f"{st.name}.M"] if has_moment(st, bridge) else [])
    return out


def curvature_weights(bridge, x) -> list:
    """[(element, weights (4,))] with ``sum weights . q_e = EI w''`` (N m) at track position x: the
    element's linear curvature, the mean of both elements' at an interior node of the beam."""
    ne, h, EI = bridge.elements_per_span, bridge.span_length / bridge.elements_per_span, bridge.EI
    on, e, xi = (np.asarray(a).item() for a in locate(bridge, [x]))
    if not on:
        raise ValueError(f"x = {x:g} m is off the spans")
    parts = [(int(e), float(xi))]
    last = bridge.spans * ne - 1
    if xi == 1.0 and e < last and ((e + 1) % ne or bridge.continuous):
        parts.append((int(e) + 1, 0.0))
    elif xi == 0.0 and e > 0 and (e % ne or bridge.continuous):
        parts.append((int(e) - 1, 1.0))
    w = 1.0 / len(parts)
    return [(k, w * EI * second_derivative(z, h)) for k, z in parts]


def second_derivative(xi, h) -> np.ndarray:
    """d^2 N / dx^2 (1/m^2 per DOF) of the cubic Hermite shape functions at local xi.

    >>> second_derivative(0.5, 2.0).tolist()
    [0.0, -0.5, 0.0, 0.5]
    """
    return np.array([-6 + 12 * xi, h * (-4 + 6 * xi), 6 - 12 * xi, h * (6 * xi - 2)]) / (h * h)


def support_elements(bridge, st: Station) -> list:
    """[(element, local deflection DOF 0 or 2)] of the elements meeting at support ``st`` (its bearings)."""
    ne, n_el = bridge.elements_per_span, bridge.spans * bridge.elements_per_span
    k = st.support
    out = []
    if k > 0:
        out.append((k * ne - 1, 2))  # the end of span k (0-based k - 1)
    if k < bridge.spans:
        out.append((k * ne, 0))  # the start of span k + 1
    return [(e, l) for e, l in out if 0 <= e < n_el]


def support_rows(bridge, st: Station) -> tuple:
    """([(element, K row (4,), M row (4,))], element list for the load share): the support's rows of the
    unreduced element matrices, per adjacent element."""
    h = bridge.span_length / bridge.elements_per_span
    ke, me = k_e(bridge.EI, h), m_e(bridge.mass_per_length, h)
    return [(e, ke[l].copy(), me[l].copy(), l) for e, l in support_elements(bridge, st)]


def load_share(bridge, st: Station, x, forces) -> np.ndarray:
    """sum_c F_c N_l(x_c) over the contacts on the support's elements (N; F pressing down, positive):
    what the contact forces put on the support directly. ``x``, ``forces``: (rows, contacts)."""
    from .geometry import hermite

    x, forces = np.asarray(x, dtype=float), np.asarray(forces, dtype=float)
    on, e, xi = locate(bridge, x)
    h = bridge.span_length / bridge.elements_per_span
    N, _ = hermite(xi, h)
    out = np.zeros(x.shape[:-1])
    for el, _, _, l in support_rows(bridge, st):
        hit = on & (e == el)
        out += np.sum(np.where(hit, forces * N[..., l], 0.0), axis=-1)
    return out


def dead_load_reactions(bridge) -> np.ndarray:
    """Self-weight reaction (N, up) of each support line, g = 9.81: m g L / 2 per bearing of separate
    spans; a continuous beam by its FE statics (exact for a uniform load: 3/8 m g L at the ends of two
    equal spans, 10/8 m g L at the middle support)."""
    from .fe import assemble

    q = bridge.mass_per_length * 9.81
    if not bridge.continuous:
        half = 0.5 * q * bridge.span_length
        return np.array([half * (1 + (0 < k < bridge.spans)) for k in range(bridge.spans + 1)])
    beam = assemble(bridge)
    h = beam.h
    fe = q * h / 2 * np.array([1.0, h / 6, 1.0, -h / 6])  # consistent uniform load, down = -fe
    f = np.zeros(beam.n + 1)
    np.add.at(f, beam.elem_dofs.ravel(), np.tile(-fe, len(beam.elem_dofs)))
    import scipy.sparse.linalg as sla

    u = np.append(sla.spsolve(beam.K.tocsc(), f[:-1]), 0.0)
    out = []
    for k in range(bridge.spans + 1):
        st = Station(f"support{k + 1}", -1, 0.0, k)
        r = 0.0
        for el, kr, _, l in support_rows(bridge, st):
            r += kr @ u[beam.elem_dofs[el]] + fe[l]
        out.append(r)
    return np.array(out)


def influence(bridge, st: Station, x, Phi=None) -> np.ndarray:
    """The station's static influence line: its moment (span station, N m) or reaction (support, N)
    under a unit downward load at each track position x, on the FE of ``bridge`` (with ``Phi``: in the
    modal basis of those modes, as the hand-coded engine with a modal cut-off sees it). By
    reciprocity one solve: ``IL(x) = -N(x) K^-1 p`` (p the station's row), plus the load's direct
    share at a support."""
    from scipy.linalg import solve

    from .fe import assemble

    beam = assemble(bridge)
    x = np.asarray(x, dtype=float)
    if st.support < 0:
        parts = curvature_weights(bridge, st.x)
    else:
        parts = [(e, kr) for e, kr, _, _ in support_rows(bridge, st)]
    p = np.zeros(beam.n + 1)
    for e, w in parts:
        np.add.at(p, beam.elem_dofs[e], w)
    p = p[:-1]
    B = beam.interpolation(x)
    if Phi is not None and Phi.size:
        K = Phi.T @ (beam.K @ Phi)
        g = Phi @ solve(K, Phi.T @ p, assume_a="pos")
    else:
        import scipy.sparse.linalg as sla

        g = sla.spsolve(beam.K.tocsc(), p)
    il = -(B @ g)
    if st.support >= 0:
        il = il + load_share(bridge, st, x[:, None], np.ones((len(x), 1)))
    return il


def mesh_error(bridge, st: Station, Phi=None, refine: int = 4) -> float:
    """Measured: max |IL - IL_fine| / max |IL_fine| (%) of the station's static influence line
    (:func:`influence`) against the full FE on a mesh ``refine`` times finer, loads every eighth of
    a fine element along the whole bridge."""
    from dataclasses import replace

    fine = replace(bridge, elements_per_span=refine * bridge.elements_per_span)
    x = np.concatenate([s + np.linspace(0.0, bridge.span_length, 8 * fine.elements_per_span + 1)
                        for s in bridge.span_starts()])
    ref = influence(fine, st, x)
    return float(100 * np.max(np.abs(influence(bridge, st, x, Phi) - ref)) / np.max(np.abs(ref)))


def mesh_warnings(setup, Phi=None, what="") -> list:
    """One line per station whose moment (or reaction) on this bridge model is further than the run's
    tolerance (``run.tolerance``, else 2 %) off the converged static influence line, measured by
    :func:`mesh_error`, with the elements per span (full FE, doubling) measured to reach it."""
    from ..accuracy import DEFAULT_TOLERANCE

    b, tol = setup.bridge, setup.tolerance if setup.tolerance is not None else DEFAULT_TOLERANCE
    out = []
    for st in setup.stations:
        err = mesh_error(b, st, Phi)
        if err <= tol:
            continue
        from dataclasses import replace

        ne = b.elements_per_span
        while ne < 64 * b.elements_per_span and mesh_error(replace(b, elements_per_span=ne), st) > tol:
            ne *= 2
        q = "reaction" if st.support >= 0 else "moment"
        out.append(f"output.stations: {st.name}'s {q} is {err:.2g} % off its converged static influence line on "
                   f"this bridge model ({b.elements_per_span} elements per span{what}); measured: {ne} elements "
                   f"per span reach {tol:g} %")
    return out
