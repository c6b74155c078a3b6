"""Solution verification: a run's error measured by refining its step (Richardson, Roache's GCI).

A run is repeated at dt/2 (and dt/4, ... where needed) with everything else the same
(:mod:`vbcs_mb.verified` drives the runs); this module compares them. The channels compared
(:func:`channels`) are every one the summary reports on:

- ``span{j}.mid.disp`` of every span, ``span{j}.mid.acc_30hz``, the EN 1990 deck acceleration
  (zero-phase 4th-order Butterworth at 30 Hz, from rest), and ``span{j}.mid.acc.peak``, the peak
  of the unfiltered midspan acceleration (what the summary reports of it: the history above
  30 Hz is the top kept modes ringing, dephased by any step's period error: Case 1 at 1 ms is
  32 % RMSD off the converged history there, and converges to 2 % only at 0.125 ms), measured,
  stated and warned about but not judged (:data:`ADVISORY`);
- of every station of ``output.stations`` (docs/stations.md) its ``disp`` and ``M`` histories,
  ``acc_30hz`` and ``acc.peak`` as the midspans' (``acc.peak`` advisory too), ``R_30hz`` as the
  contact forces' ``force_30hz``;
- ``{body}.disp`` of every vehicle body and ``{body}.acc_30hz``, its acceleration (the second
  difference of its displacement, low-passed at 30 Hz: the 30 Hz filter takes away the
  difference's noise, the band a ride-comfort or car-body check reads);
- of every contact's force (N, weight included) ``contact{c}.force.peak``, its extremes (min, max:
  what the summary reports of it), and ``contact{c}.force_30hz``, its history low-passed at 30 Hz
  (from its static value). The raw history is not compared: on a tabulated profile the damper
  force c V r' jumps at every point, and a sampled history of jumps converges only as dt^(1/2)
  in any norm over time, whatever the integrator (a heavily damped sprung mass at 389 km/h over
  a 50 mm table: 9 % at 15 us); its extremes and its 30 Hz band converge as the state does.

Every channel is computed from the rows on the coarsest run's time grid t_k = k h_0 (every run's
grid holds it: the steps are h_0 / 2^i), as the summary computes it from the rows it reports; the
30 Hz channels over the part no filter edge sets (:func:`vbcs_mb.analysis.settle_time` before the end). The error of a channel is the paper's
Eq. 17, normalised by the finest run's channel:

    d_i = ||x_{i+1} - x_i|| / ||x_m||   (percent, ||.|| the 2-norm over the common grid).

Estimate of the finest run's error (x_m, step h_m), from the last two or three runs:

- three or more runs: the observed order p = log2(d_{m-2} / d_{m-1}), used clipped to
  [P_MIN, FORMAL_ORDER] (a larger p is taken as the formal 2, never as a licence; a smaller one
  at P_MIN, where non-smooth channels - a wheel lifting off - converge slowly), and
  E = 1.25 d_{m-1} / (2^p - 1) (Roache's grid convergence index, safety factor 1.25);
- two runs: the order cannot be observed; E = 3 d / (2^2 - 1) = d (the GCI's factor 3 for two
  grids with the formal order 2);
- oscillatory convergence (the last two differences point opposite ways: their inner product
  (x_{m-1} - x_{m-2}) . (x_m - x_{m-1}) <= 0, for a peak a change of sign): Richardson assumes
  x_h = x + C h^p and does not hold, the order is not observed (None) and E = FS_THREE x the
  larger of the two differences, no extrapolation (or the estimate above, if larger: the guard
  only adds caution). A peak of a ringing history jumps between
  its local maxima as the step changes (Exudyn's undamped top FE modes at 20 km/h: 0.0813,
  0.0853, 0.0843 m/s^2 at 0.25, 0.125, 0.0625 ms, an "order" of 2.03 and a Richardson estimate
  of 0.49 % where the run at a quarter of the finest step differed by 1.99 %).

A difference below ROUNDOFF (percent) is at round-off: E = d, no order. The estimate of an
earlier run i is ||x_i - x_m|| / ||x_m|| + E (never below what the finest run differs by).

>>> t = np.linspace(0.0, 1.0, 101)
>>> exact = np.sin(2 * np.pi * t)
>>> runs = [exact + 0.04 * h * h * np.cos(3 * t) for h in (1.0, 0.5, 0.25)]   # an error of order 2
>>> E, p = estimate(runs)
>>> true = 100 * float(np.linalg.norm(runs[2] - exact) / np.linalg.norm(runs[2]))
>>> round(p, 3), round(E / true, 3)      # the order observed; the estimate 1.25 x the true error
(2.0, 1.25)
"""

from __future__ import annotations

import math

import numpy as np

FORMAL_ORDER = 2.0  # every integrator here (central differences, Chen-Ricles, Newmark, generalized-alpha)
P_MIN = 0.5
FS_TWO, FS_THREE = 3.0, 1.25  # Roache's safety factors (two grids with the formal order; three, observed)
ROUNDOFF = 1e-7  # percent: relative differences below this are round-off


def channels(setup, data: dict, dt: float, skip=()) -> dict:
    """{name: array on the run's own grid} of every channel the verification compares; a 30 Hz channel named in
    ``skip`` is None, in its place (its caller low-passes it on a finer grid: :func:`compared_run`)."""
    from .analysis import lowpass

    out = {}
    m = int(math.ceil(_settle() / dt))

    def band(name, x, start=0.0):
        """x low-passed at 30 Hz, held at ``start`` before it (from rest: 0)."""
        out[name] = None if name in skip else lowpass(np.concatenate([np.full(m, start), x]), dt)[m:]

    for j in range(1, setup.bridge.spans + 1):
        out[f"span{j}.mid.disp"] = data[f"span{j}.mid.disp"]
        out[f"span{j}.mid.acc.peak"] = np.array([np.max(np.abs(data[f"span{j}.mid.acc"]))])
        band(f"span{j}.mid.acc_30hz", data[f"span{j}.mid.acc"])
    for st in setup.stations:  # output.stations: what the summary reports of them
        for q in ("disp", "M"):
            if f"{st.name}.{q}" in data:
                out[f"{st.name}.{q}"] = data[f"{st.name}.{q}"]
        if f"{st.name}.R" in data:
            r = data[f"{st.name}.R"]
            band(f"{st.name}.R_30hz", r, r[0])
        if f"{st.name}.acc" in data:
            out[f"{st.name}.acc.peak"] = np.array([np.max(np.abs(data[f"{st.name}.acc"]))])
            band(f"{st.name}.acc_30hz", data[f"{st.name}.acc"])
    for b in setup.vehicle.bodies:
        y = data[f"{b.name}.disp"]
        out[f"{b.name}.disp"] = y
        band(f"{b.name}.acc_30hz", second_difference(y, dt))
    for c in setup.vehicle.contacts:
        f = data[f"{c.name}.force"]
        out[f"{c.name}.force.peak"] = np.array([np.min(f), np.max(f)])
        band(f"{c.name}.force_30hz", f, f[0])
    return out


def _settle() -> float:
    from .analysis import settle_time

    return settle_time()


def second_difference(y, dt: float) -> np.ndarray:
    """(y[k+1] - 2 y[k] + y[k-1]) / dt^2 inside; 0 at the start (at rest), the last value repeated at the end."""
    y = np.asarray(y, dtype=float)
    a = np.zeros_like(y)
    if y.size >= 3:
        a[1:-1] = (y[2:] - 2 * y[1:-1] + y[:-2]) / (dt * dt)
        a[-1] = a[-2]
    return a


def on_grid(rows: dict, stride: int, n: int) -> dict:
    """Every ``stride``-th row of a run's channels: the common grid of n + 1 points."""
    return {k: v[: stride * n + 1: stride] for k, v in rows.items()}


def compared(setup, rows: dict, dt: float, skip=()) -> dict:
    """:func:`channels` of rows on the common grid (step dt), the 30 Hz channels without their last settle time
    (where the zero-phase filter's backward pass starts from the record's cut); ``skip``: as :func:`channels`."""
    cut = _cut(len(rows["t"]), dt)  # a record shorter than that has no 30 Hz channels (as the summary)
    return {k: (v[:cut] if k.endswith("_30hz") and v is not None else v)
            for k, v in channels(setup, rows, dt, skip).items() if cut > 0 or not k.endswith("_30hz")}


def _cut(n: int, dt: float) -> int:
    """How many of n samples (step dt) a 30 Hz channel keeps: all but the last settle time."""
    return n - int(math.ceil(_settle() / dt))


def compared_run(setup, rows: dict, h: float, stride: int, n: int) -> dict:
    """:func:`compared` of a run at step h on the common grid (every ``stride``-th row, n + 1 points, step
    stride h), its deck accelerations and contact forces low-passed on the run's own grid before they are sampled:
    a finer run's top modes, sampled on the coarser grid, alias below 30 Hz (Exudyn's undamped Case 1 to 0.2 s: the 30 Hz band's
    differences between runs at 1, 0.5, 0.25, 0.125 ms, sampled every 1 ms, were 0.15, 0.64, 7.1 %: diverging;
    low-passed first, 0.14, 0.033, 0.008 %: second order). The stride-1 run is :func:`compared` itself."""
    from .analysis import lowpass

    filtered = filtered_rows(setup) if stride > 1 else {}  # not also low-passed on the common grid: replaced here
    out = compared(setup, on_grid(rows, stride, n), stride * h, skip=filtered)
    m, cut = int(math.ceil(_settle() / h)), _cut(n + 1, stride * h)
    for name, src in filtered.items():
        if name in out:  # from rest (a force from its first value), on the run's grid; then sampled
            x = rows[src]
            y = lowpass(np.concatenate([np.full(m, 0.0 if src.endswith(".acc") else x[0]), x]), h)[m:]
            out[name] = y[: stride * n + 1: stride][:cut]
    return out


def filtered_rows(setup) -> dict:
    """{30 Hz channel: the row it is low-passed from} of the channels :func:`compared_run` filters on a run's own
    grid: the midspans' and the stations' accelerations, the stations' reactions and the contact forces (a body's
    acceleration is the second difference of its sampled displacement: it has no finer row)."""
    out = {f"span{j}.mid.acc_30hz": f"span{j}.mid.acc" for j in range(1, setup.bridge.spans + 1)}
    for st in setup.stations:
        out.update({f"{st.name}.acc_30hz": f"{st.name}.acc", f"{st.name}.R_30hz": f"{st.name}.R"})
    out.update({f"{c.name}.force_30hz": f"{c.name}.force" for c in setup.vehicle.contacts})
    return out


def reported(setup, result, dt: float) -> dict:
    """:func:`compared` of a reported result (rows on its output grid, step dt): its 30 Hz bands of the deck
    accelerations and contact forces as the verification compared them (``result.parts["deck_30hz"]``:
    low-passed on the finest run's own grid, then sampled), where the run was finer than its output grid."""
    out = compared(setup, result.channels, dt)
    for name, x in (result.parts.get("deck_30hz") or {}).items():
        if name in out:
            out[name] = x[: out[name].size]
    return out


def differences(levels: list) -> dict:
    """{channel: [d_0, d_1, ...]} (percent) between consecutive runs (``levels``: on_grid dicts, coarse first)."""
    fine = levels[-1]
    out = {}
    for name, ref in fine.items():
        scale = float(np.linalg.norm(ref))
        out[name] = [_rel(levels[i + 1][name] - levels[i][name], scale) for i in range(len(levels) - 1)]
    return out


def _rel(diff, scale: float) -> float:
    d = float(np.linalg.norm(diff))
    if d == 0.0:
        return 0.0
    return 100.0 * d / scale if scale > 0 and np.isfinite(d) else math.inf


def estimate(runs: list) -> tuple:
    """(E in percent, observed order or None) of the finest of ``runs`` (one channel, on a common grid,
    coarse first, steps halving)."""
    scale = float(np.linalg.norm(runs[-1]))
    d = [_rel(runs[i + 1] - runs[i], scale) for i in range(len(runs) - 1)]
    return from_differences(d, oscillates(runs))


def oscillates(runs: list) -> bool:
    """Whether the last two differences of ``runs`` (one channel, coarse first) point opposite ways.

    >>> oscillates([np.array([0.0813]), np.array([0.0853]), np.array([0.0843])])
    True
    """
    if len(runs) < 3:
        return False
    a, b = np.ravel(runs[-2] - runs[-3]), np.ravel(runs[-1] - runs[-2])
    return bool(np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and float(a @ b) <= 0.0)


def from_differences(d: list, oscillating: bool = False) -> tuple:
    """(E, p) from the differences d_i (percent) between consecutive runs of halving steps; ``oscillating``:
    the last two differences point opposite ways (:func:`oscillates`)."""
    last = d[-1]
    if not np.isfinite(last):
        return math.inf, None
    if last <= ROUNDOFF:
        return last, None
    if len(d) < 2:
        return FS_TWO * last / (2.0**FORMAL_ORDER - 1.0), None
    prev = d[-2]
    p = math.log2(prev / last) if prev > 0 else P_MIN
    used = min(max(p, P_MIN), FORMAL_ORDER)
    E = FS_THREE * last / (2.0**used - 1.0)
    if oscillating:  # never below what the sizes alone give (a non-contracting oscillation: at P_MIN)
        return max(E, FS_THREE * max(prev, last)), None
    return E, p


def verify_levels(levels: list, steps: list) -> dict:
    """Per channel {"error", "order", "steps"} (percent, -, s) of the finest run, and the earlier runs' errors.

    ``levels``: :func:`on_grid` dicts of the runs at ``steps`` (coarse first, each half the one before)."""
    diffs = differences(levels)
    out, earlier = {}, {}
    fine = levels[-1]
    for name, d in diffs.items():
        wave = oscillates([lv[name] for lv in levels])
        E, p = from_differences(d, wave)
        out[name] = {"error": _finite(E), "order": None if p is None else round(p, 3)}
        if wave:
            out[name]["oscillating"] = True
        if advisory(name):
            out[name]["advisory"] = True
        scale = float(np.linalg.norm(fine[name]))
        earlier[name] = [_rel(levels[i][name] - fine[name], scale) + E for i in range(len(levels) - 1)] + [E]
    return {"channels": out, "level_errors": earlier}


def _finite(x):
    return float(x) if np.isfinite(x) else None


#: channels measured and reported but not judged (advisory): the peak of the unfiltered midspan acceleration. It
#: is set by the model's highest modes ringing, beyond what the model represents: the hand-coded engine keeps the
#: modes to its cut-off (43 Hz on Case 1), Exudyn's FE bridge every one of its mesh (to thousands of Hz, where a
#: beam mesh's frequencies are no longer the beam's), and an undamped bridge never lets them die out, so the peak
#: converges only once the step resolves them (Case 1 in Exudyn: +-5 % between halvings, still 8 % at 31 us,
#: oscillating, every judged channel within 0.3 % at 0.25 ms). The design check reads the 30 Hz acceleration
#: (EN 1990 A2.4.4.2.1: ``span{j}.mid.acc_30hz``, judged). An advisory channel is estimated like every other one
#: and flagged ``"advisory": true`` in the block; above the tolerance it is a warning of the run
#: (:func:`advisories`), never silent; a non-finite one is judged (governs: a NaN is never accepted).
ADVISORY = (".acc.peak",)


def advisory(name: str) -> bool:
    """Whether a channel is measured but not judged (:data:`ADVISORY`).

    >>> advisory("span2.mid.acc.peak"), advisory("span2.mid.acc_30hz"), advisory("contact1.force.peak")
    (True, False, False)
    """
    return name.endswith(ADVISORY)


def judged(channels: dict) -> list:
    """The names of ``channels`` (name: {"error", ...}) that decide a run: every one but the advisory ones whose
    estimate is finite; all of them if nothing else is compared."""
    out = [k for k, c in channels.items() if not advisory(k) or c["error"] is None]
    return out or list(channels)


def governing(block: dict):
    """(channel, error) with the largest estimate among the judged channels (:func:`judged`; None errors: not
    finite, govern first)."""
    ch = block["channels"]
    name = max(judged(ch), key=lambda k: math.inf if ch[k]["error"] is None else ch[k]["error"])
    return name, ch[name]["error"]


def advisories(block: dict, tolerance: float) -> list:
    """One warning line for each advisory channel whose (finite) estimated error is above ``tolerance``.

    >>> block = {"dt_reported": 2.5e-4, "channels": {"span1.mid.acc.peak": {"error": 6.1, "oscillating": True},
    ...                                               "span1.mid.acc_30hz": {"error": 0.31}}}
    >>> advisories(block, 2.0)[0][:108]
    "verification: span1.mid.acc.peak (the unfiltered acceleration's peak) is estimated 6.1 % off at dt = 0.00025"
    """
    out = []
    for name, c in block["channels"].items():
        if advisory(name) and c["error"] is not None and c["error"] > tolerance:
            span = name.split(".")[0]
            out.append(f"verification: {name} (the unfiltered acceleration's peak) is estimated {c['error']:.3g} % "
                       f"off at dt = {block['dt_reported']:g} s{' (oscillating)' if c.get('oscillating') else ''}, "
                       f"above run.tolerance {tolerance:g} %: advisory, not judged (the model's top modes ringing); "
                       f"the EN 1990 deck acceleration {span}.mid.acc_30hz is judged")
    return out


def step_for(h: float, error: float, order, tolerance: float, oscillating: bool = False) -> float:
    """The step predicted to meet ``tolerance`` from a run at h with estimated ``error``: h (tol / E)^(1 / p),
    p the observed order clipped as in :func:`from_differences` (the formal 2 when not observed; P_MIN when
    the runs oscillate: no order is known, the prediction is the cautious one), with a margin of 0.8 on the
    tolerance."""
    p = P_MIN if oscillating else FORMAL_ORDER if order is None else min(max(order, P_MIN), FORMAL_ORDER)
    if error is None or not error > 0:
        return h
    return h * (0.8 * tolerance / error) ** (1.0 / p)
