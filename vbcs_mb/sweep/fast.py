"""The fast path of a sweep: moving-force crossings solved as exact modal oscillators.

A vehicle of constant axle forces (``moving_force``, ``hslm``) has no dynamics of its
own, so a crossing is the bridge's modal oscillators under known forces
(:mod:`.modal`). :func:`crossing` returns the summary numbers a run of the general
engine writes (:func:`vbcs_mb.analysis.summarize`: peaks, quasi-static peak, DAF,
``max_deck_acceleration_30hz`` from :func:`vbcs_mb.analysis.deck_acceleration_peak`,
contact-force extremes) for the same :class:`~vbcs_mb.setup.Setup`: the same FE modes,
cut-off, Rayleigh damping, time grid (t_k = k dt, k = 0 .. n_steps) and t_end. It
differs from ``vbcs run --engine handcoded`` only by that engine's integrator error
(central differences: below 0.1 % on every summary metric, tests/test_fast.py).

A vehicle that is not moving forces is refused with one line (:class:`NotMovingForces`).
:func:`run_fast` runs a sweep's grid this way (``vbcs sweep ... --fast``, ``vbcs envelope``).
"""

from __future__ import annotations

import time

import numpy as np

from .grid import SweepError

ENGINE = "modal"  # the fast path's name in sweep.json and the run ids


class NotMovingForces(SweepError):
    """The fast path solves moving-force vehicles only."""


def axle_forces(setup):
    """(P in N pressing down, x in m along the vehicle) of a moving-force vehicle, else NotMovingForces."""
    v = setup.vehicle
    if v.bodies or v.springs:
        raise NotMovingForces(
            f"{setup.source}: the fast path solves moving-force vehicles only (vehicle '{v.name}' has "
            f"{len(v.bodies)} bodies and {len(v.springs)} springs); use the general engine: vbcs sweep without --fast")
    return np.array([c.load for c in v.contacts], float), np.array([c.x for c in v.contacts], float)


def modal_cutoff(setup) -> float:
    """The hand-coded engine's modal cut-off (Hz) for this set-up: its ``[handcoded] modal_cutoff_hz``
    ("auto": :func:`vbcs_mb.engines.modes.needed_hz`), so the fast path keeps the modes the general engine keeps."""
    from ..engines.modes import cutoff

    return cutoff(setup.options.get("handcoded", {}).get("modal_cutoff_hz", "auto"), setup)


class Bridges:
    """:class:`~.modal.ModalBridge` per (bridge, dt, cut-off): the eigen-solve once for all speeds and trains."""

    def __init__(self):
        self._cache = {}

    def __call__(self, setup):
        from .modal import ModalBridge

        key = (setup.bridge, setup.dt, modal_cutoff(setup))
        if key not in self._cache:
            self._cache[key] = ModalBridge(*key)
        return self._cache[key]


def series(setup, bridges=None) -> dict:
    """One crossing's midspan channels at t_k = k dt: ``t``, ``span{j}.mid.disp|vel|acc`` (the
    channels a run writes) and ``span{j}.mid.quasi_static`` (the static crawl's deflection)."""
    P, x0 = axle_forces(setup)
    mb = (bridges or Bridges())(setup)
    n = setup.n_steps
    f, qs = mb.loads(P, x0, setup.speed, n, setup.motion)
    disp, vel, acc = mb.respond(f)
    out = {"t": np.arange(n + 1) * setup.dt}
    for j in range(setup.bridge.spans):
        for q, x in (("disp", disp[j]), ("vel", vel[j]), ("acc", acc[j]), ("quasi_static", qs[:, j])):
            out[f"span{j + 1}.mid.{q}"] = x
    return out


def summarize(setup, data: dict) -> dict:
    """The summary numbers of :func:`vbcs_mb.analysis.summarize` from :func:`series`."""
    from ..analysis import deck_acceleration_peak, engineering

    P, _ = axle_forces(setup)
    peaks, daf, qpeak, dacc = {}, {}, {}, {}
    for j in range(1, setup.bridge.spans + 1):
        name = f"span{j}"
        for q in ("disp", "vel", "acc"):
            peaks[f"{name}.mid.{q}"] = float(np.max(np.abs(data[f"{name}.mid.{q}"])))
        qpeak[name] = float(np.max(np.abs(data[f"{name}.mid.quasi_static"])))
        daf[name] = peaks[f"{name}.mid.disp"] / qpeak[name] if qpeak[name] > 0 else None
        dacc[name] = deck_acceleration_peak(data[f"{name}.mid.acc"], setup.dt)[0]
    n = len(data["t"]) - 1
    return {
        **engineering(peaks, qpeak, daf, dacc, float(P.min()), float(P.max()),
                      1.0 if (P > 0).any() else None),  # the forces are their static values
        "contact_law": setup.contact_law, "separations": 0, "airborne_time": 0.0, "longest_flight": 0.0,
        "unloading_ratio_max": 0.0 if (P > 0).any() else None,  # a moving force never leaves the rail
        "steps": n,
        "dt": setup.dt,
        "t_end": n * setup.dt,
        "engine": ENGINE,
    }


def crossing(setup, bridges=None) -> dict:
    """Summary numbers of one moving-force crossing (the keys of :func:`vbcs_mb.analysis.summarize`)."""
    return summarize(setup, series(setup, bridges))


def timed_crossing(setup, bridges=None) -> tuple[dict, float]:
    t0 = time.perf_counter()
    s = crossing(setup, bridges)
    return s, time.perf_counter() - t0


def run_fast(plan, progress=True, lock=True):
    """Every point of ``plan`` (made with ``engine=ENGINE, keep=True``) by the fast path, in this
    process; writes sweep.json and sweep.csv (the columns of a sweep); returns a core.SweepResult.
    ``plan.out`` is checked and locked while it writes (``lock``; False: the caller holds it).

    Every point's set-up is built, and checked to be moving forces, before the first
    crossing. A point whose set-up fails (e.g. ``run.t_end`` shorter than a step) is a
    failed row, as in a sweep; Ctrl-C or SIGTERM stops with the finished rows written.
    """
    from ..errors import VbcsError
    from ..resultfolder import sweep_folder
    from ..scenario.loader import load
    from .core import SweepResult
    from .executors import failed_row

    t0 = time.perf_counter()
    res = SweepResult(plan, {})
    setups = {}
    for p in plan.points:
        scenario = plan.scenarios.get(p.index) or load(plan.scenario, list(p.overrides))
        try:
            setups[p.index] = scenario.to_setup()
        except VbcsError as e:
            res.rows[p.index] = failed_row(p.id, f"{type(e).__name__}: {e}")
            res.failed += 1
    for st in setups.values():
        axle_forces(st)  # refuses the whole sweep at once, before anything is written
        if st.stations:
            raise SweepError(f"{st.source}: output.stations: the fast path reports the midspans only; use the "
                             "general engine: vbcs sweep without --fast")
    held = sweep_folder(plan.out) if lock else None
    try:
        return _crossings(plan, res, setups, progress, t0)
    finally:
        if held is not None:
            held.release()


def _crossings(plan, res, setups, progress, t0):
    from ..errors import VbcsError
    from .core import _progress, previous_sweep, write_csv, write_manifest
    from .executors import failed_row, sigterm_as_interrupt
    from .worker import metrics

    res.notes = previous_sweep(plan)
    write_manifest(plan, "fast")
    bridges = Bridges()
    bar = _progress(len(plan.points), 0, progress)
    try:
        with sigterm_as_interrupt():
            for p in plan.points:
                if p.index in setups:
                    try:
                        summary, wall = timed_crossing(setups[p.index], bridges)
                        res.rows[p.index] = {"id": p.id, "status": "ok", "error": "", **metrics(summary, wall)}
                    except VbcsError as e:
                        res.rows[p.index] = failed_row(p.id, f"{type(e).__name__}: {e}")
                        res.failed += 1
                res.executed += 1
                bar.update(1)
    except KeyboardInterrupt:
        res.interrupted = True
    finally:
        bar.close()
        write_csv(plan.out / "sweep.csv", plan, res.rows)
        res.wall_time = time.perf_counter() - t0
    return res
