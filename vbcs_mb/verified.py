"""A verified run: the crossing at its step and at halved steps, its error measured, right or refused.

``run.verify`` (default "on"): :func:`run` builds the engine at the run's step h and at h/2
(the build's parts that do not depend on the step are cached: the FE model's modes, the
vehicle, the compiled kernels), compares every channel the summary reports on
(:mod:`vbcs_mb.verification`) and

- accepts when the estimated error of the finest run is within ``run.tolerance`` on every
  judged channel (the advisory ones, :data:`vbcs_mb.verification.ADVISORY`, are estimated and,
  above the tolerance, warned about in one line each); two runs cannot observe the order, so a run at h/4 is added unless the two-run
  estimate (the GCI's factor 3) is within a quarter of the tolerance (TWO_RUNS);
- otherwise, with "on", halves again (a one-line notice in the summary's ``warnings``)
  while the resource estimate allows (:func:`vbcs_mb.estimate.check_resources` of the next
  run) and at most MAX_HALVINGS times; with "refuse" (or beyond the budget) refuses in one
  line naming the channel, its estimated error and the step that meets the tolerance. From
  three runs on, an error that even the formal order 2 cannot bring within the tolerance by
  the budget's step (:func:`vbcs_mb.verification.step_for`) is refused at once: the halvings
  on the way would only be spent on a refusal.

The reported result is the finest run, sampled on the run's own grid (t_k = k dt: the
timeseries and every consumer keep the step they asked for); its summary is computed from
those rows and gets the ``verification`` block. Not the extrapolated one: Richardson
extrapolation of a phase error is not a better history (it averages two phases).

The a-priori rules (:mod:`vbcs_mb.accuracy`, central differences' stability) are the
pre-check: a step they refuse with "on" makes the first run start at the largest h / 2^k
they accept (a notice); "refuse" refuses there, with their advice. ``run.dt = "auto"``: the
run starts at paper Eq. 13's step (rounded down) and, once verified, doubles the coarsest
step while its estimated error stays within the tolerance (at most MAX_DOUBLINGS times):
``verified_dt`` is the coarsest step that meets ``run.tolerance``, and the output grid.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from . import verification as vf
from .errors import DivergedError, ScenarioError, VbcsError, VerificationRefused
from .memo import by_identity
from .result import Result

MAX_HALVINGS = 6  # the finest run: the requested step / 64
MAX_DOUBLINGS = 3  # dt = "auto": up to 8 x the starting step
#: two runs are enough only for an estimate within TWO_RUNS x the tolerance; above it a third run observes the
#: order (found by the input-space table: a moving force at 199 km/h, Chen-Ricles at 3.34 / 1.67 ms, whose
#: acceleration peaks agreed to 0.56 % while the finer run was 3.3 % off: convergence not yet asymptotic)
TWO_RUNS = 0.25
NORM = ("Eq. 17: ||x - x'|| / ||x_finest|| (percent) between runs at halving steps, on the coarsest run's grid; "
        "30 Hz channels without the last 0.1 s")


def tolerance_of(setup, engine: str) -> float:
    from .accuracy import TOLERANCE

    return setup.tolerance if setup.tolerance is not None else TOLERANCE[engine]


def run(setup, engine: str, provenance=None, log=None, on_first=None, allow_large=False, signals=None,
        stream=None) -> Result:
    """The verified run of ``setup`` on ``engine`` (in memory); see the module doc. ``on_first(eng)``: the
    ``on_step`` hook of a recording (rerun, the live view), given the reported run once it is known: that run
    is repeated with the recorder, which sees its output grid; ``log(line)``: notices as they happen;
    ``signals``: a :class:`~vbcs_mb.run.Signals` the caller installed (every run stops on it); ``stream``:
    a (partial) folder the first run's ``timeseries.csv`` is written into as it goes (nothing computed is
    lost if the process dies; the caller writes the reported result over it)."""
    try:
        return _run(setup, engine, provenance, log, on_first, allow_large, signals, stream)
    finally:
        _compared.forget()  # the runs' arrays go with the result


def _run(setup, engine, provenance, log, on_first, allow_large, signals, stream) -> Result:
    from .run import simulate

    mode, tol, h_out = setup.verify, tolerance_of(setup, engine), setup.dt
    notices, levels = [], []  # levels: (h, Result)

    def notice(line):
        notices.append(line)
        if log is not None:
            log(line)

    def level(h, first=False, hook=None, built=None):
        eng = built or _build(setup, engine, h)
        try:
            res = simulate(eng, stream if first else None, provenance, signals=signals, analyse=False,
                           on_step=hook(eng) if hook else None, summary_file=False)
            if hasattr(eng, "flights"):  # the wheels' flights, located within the steps (the reported run's)
                res.parts["flights"] = eng.flights()
            return res
        finally:
            eng.close()

    h, built = _start(setup, engine, mode, notice)
    while True:  # the first pair of runs; a coarse run that diverges moves the pair down
        try:
            levels = [(h, level(h, first=True, built=built))]
            if levels[0][1].status == "complete":
                levels.append((h / 2, level(h / 2)))
            break
        except DivergedError as e:
            if mode != "on" or _halvings(h_out, h / 2) > MAX_HALVINGS:
                raise
            notice(f"verification: the run at dt = {h:g} s diverged ({str(e).split(';')[0]}); starting at "
                   f"dt = {h / 2:g} s")
            h, built = h / 2, None
    if levels[-1][1].status != "complete":  # interrupted: what was computed, unverified
        res = levels[-1][1]
        res.summary["verification"] = {"mode": mode, "status": res.status, "tolerance": tol}
        return _report(setup, levels[-1], [], h_out, res.summary["verification"], notices)
    while True:
        block = _block(setup, levels, tol)
        name, err = vf.governing(block)
        if err is not None and err <= tol and (len(levels) >= 3 or err <= TWO_RUNS * tol):
            break
        h_m = levels[-1][0]
        order_needed = len(levels) == 2
        over = (_halvings(h_out, h_m / 2) > MAX_HALVINGS or not _fits(setup, engine, h_m / 2, allow_large)
                or not order_needed and _hopeless(err, h_m, h_out, tol))
        if over or (mode == "refuse" and not order_needed):
            _refuse(setup, block, name, err, h_m, tol, mode, over, levels[-1])
        if not order_needed:
            notice(f"verification: {name} is {_pct(err)} off at dt = {h_m:g} s (run.tolerance {tol:g} %); "
                   f"repeating at dt = {h_m / 2:g} s")
        nxt = level(h_m / 2)
        if nxt.status != "complete":
            return _report(setup, (h_m / 2, nxt), [], h_out, {"mode": mode, "status": nxt.status}, notices)
        levels.append((h_m / 2, nxt))
    if setup.dt_auto:
        levels, block = _coarsen(setup, engine, levels, block, tol, level)
    verified = [lv for lv, e in zip(levels, _level_errors(block)) if e is not None and e <= tol]
    out_dt = verified[0][0] if setup.dt_auto and verified else h_out
    if on_first is not None:  # a recording or a live view: the reported run again, the recorder on its output grid
        h_m, stride = levels[-1][0], int(round(out_dt / levels[-1][0]))
        levels[-1] = (h_m, level(h_m, hook=lambda eng: _every(on_first(eng), stride)))
    block.update(mode=mode, status="verified", verified_dt=verified[0][0] if verified else None)
    for line in vf.advisories(block, tol):
        notice(line)
    return _report(setup, levels[-1], levels, out_dt, block, notices)


def _hopeless(err, h_m, h_out, tol) -> bool:
    """Whether even the formal order (2, the most any integrator here converges at) predicts a step finer than
    the budget's run.dt / 2^MAX_HALVINGS for ``err``: the runs on the way there would be spent on a refusal.
    (Not the observed order: a pre-asymptotic one is low, Case 1's peak at 0.25 ms observes 0.49 and
    then converges at 2 by 62.5 us.)"""
    if err is None:
        return False
    step = vf.step_for(h_m, err, vf.FORMAL_ORDER, tol)
    return math.log2(h_out / step) > MAX_HALVINGS + 1e-9


def _every(hook, stride):
    """``hook`` called at every ``stride``-th step only (step k -> k / stride), or None."""
    if hook is None:
        return None
    return lambda eng, k: hook(eng, k // stride) if k % stride == 0 else None


def _build(setup, engine, h):
    from .engines import make_engine

    # "level": the pre-check's slack applies
    return make_engine(engine, replace(setup, dt=h, t_end=_t_end(setup), verify="level"))


def _t_end(setup) -> float:
    """Every run's end: t_end on the asked grid, so every run ends on its last point (round(t_end / h) would drop
    it for some t_end); with ``run.dt = "auto"`` on the grid of the coarsest step the search may reach
    (2^MAX_DOUBLINGS x the first), and not before t_end, so the output grid reaches t_end whatever step it
    verifies (Case 1 to 0.5 s from 0.635 ms verified at 5.08 ms: its grid ended at 0.49784 s before).

    >>> from types import SimpleNamespace as S
    >>> round(_t_end(S(t_end=0.5, dt=0.635e-3, n_steps=787, dt_auto=True)), 5)   # 99 steps of 5.08 ms
    0.50292
    """
    if not setup.dt_auto:
        return setup.n_steps * setup.dt
    k = 2**MAX_DOUBLINGS
    return math.ceil(setup.t_end / (k * setup.dt) - 1e-9) * k * setup.dt


def _start(setup, engine, mode, notice) -> tuple:
    """(step, engine built at it) of the first run: the requested step, or with "on" the largest h / 2^k the
    pre-check accepts."""
    h = setup.dt
    for _ in range(MAX_HALVINGS + 1):
        try:
            return h, _build(setup, engine, h)
        except ScenarioError as e:
            advised = _advised(e)
            if mode != "on" or advised is None:
                raise
            k = max(1, math.ceil(math.log2(h / advised) - 1e-12))
            if _halvings(setup.dt, h / 2**k) > MAX_HALVINGS:
                raise
            notice(f"verification: the pre-check refuses dt = {h:g} s ({e.message.split(';')[0]}); starting at "
                   f"dt = {h / 2**k:g} s")
            h /= 2**k
    return h, _build(setup, engine, h)


def _advised(e):
    return getattr(e.__cause__ or e.__context__, "advised", None) or getattr(e, "advised", None)


def _halvings(h_out, h) -> int:
    return int(round(math.log2(h_out / h)))


def _fits(setup, engine, h, allow_large) -> bool:
    from .estimate import check_resources
    from .errors import ResourceError

    try:
        check_resources(replace(setup, dt=h), engine, allow_large=allow_large)
        return True
    except ResourceError:
        return False


def _grids(setup, levels):
    """Every run's verified channels on the coarsest of ``levels``' grid."""
    h0 = levels[0][0]
    n = min(int(len(r.t) - 1) // int(round(h0 / h)) for h, r in levels)  # every run ends at _t_end
    return [_compared(setup, r, h, int(round(h0 / h)), n) for h, r in levels]


@by_identity(keep=8)  # a run's channels on a grid, once: _block and _level_table both need them; forgotten by run()
def _compared(setup, result, h, stride, n):
    return vf.compared_run(setup, result.channels, h, stride, n)


def _block(setup, levels, tol) -> dict:
    """The verification block: the finest run's estimate from the last three runs (two if only two),
    and every run's estimated error (its difference from the finest plus the finest's estimate)."""
    use = levels[-3:]
    v = vf.verify_levels(_grids(setup, use), [h for h, _ in use])
    steps = [h for h, _ in use]
    for d in v["channels"].values():
        d["steps"] = steps
    name, err = vf.governing(v)
    return {"tolerance": tol, "norm": NORM, "reported": "the finest run, on the output grid",
            "steps": [h for h, _ in levels], "dt_reported": levels[-1][0],
            "governing": {"channel": name, "error": err, "order": v["channels"][name]["order"]},
            "channels": v["channels"], "levels": _level_table(setup, levels, v["channels"]), "runs": len(levels)}


def _level_table(setup, levels, chans) -> list:
    grids = _grids(setup, levels)
    fine = grids[-1]
    judge = set(vf.judged(chans))
    rows = []
    for (h, r), g in zip(levels, grids):
        worst = 0.0
        for name, x in fine.items():
            if name not in judge:  # measured, not judged (verification.ADVISORY)
                continue
            E = chans[name]["error"]
            e = math.inf if E is None else vf._rel(g[name] - x, float(np.linalg.norm(x))) + E
            worst = max(worst, e)
        rows.append({"dt": h, "error": vf._finite(worst)})
    return rows


def _level_errors(block):
    return [lv["error"] for lv in block["levels"]]


def _coarsen(setup, engine, levels, block, tol, level):
    """dt = "auto": double the coarsest step while its estimated error stays within the tolerance."""
    for _ in range(MAX_DOUBLINGS):
        if block["levels"][0]["error"] is None or block["levels"][0]["error"] > tol:
            break
        h = 2 * levels[0][0]
        try:
            res = level(h)
        except VbcsError:  # refused by the pre-check or diverged: the coarsest is the coarsest
            break
        if res.status != "complete":
            break
        table = _level_table(setup, [(h, res)] + levels, block["channels"])
        if not (table[0]["error"] is not None and table[0]["error"] <= tol):
            break
        levels = [(h, res)] + levels
        block.update(levels=table, steps=[x for x, _ in levels], runs=len(levels))
    return levels, block


def _refuse(setup, block, name, err, h_m, tol, mode, over, finest):
    from .accuracy import floor3

    ch = block["channels"][name]
    step = floor3(vf.step_for(h_m, err, ch["order"], tol, ch.get("oscillating", False)))
    why = ("beyond the verification's budget (run.dt / 64, or the resource estimate)" if over else
           "run.verify = \"refuse\"")
    e = VerificationRefused(setup.source, "run.dt", f"the estimated error of {name} is {_pct(err)} at dt = "
                            f"{h_m:g} s (measured by step halving), above run.tolerance = {tol:g} % ({why}); "
                            f"use run.dt <= {step:.3g} s")
    e.finest, e.advised = finest, step  # (step, Result) of the finest run; the step advised
    raise e


def _pct(err) -> str:
    return "not finite" if err is None else f"{err:.3g} %"


def _report(setup, finest, levels, out_dt, block, notices) -> Result:
    """The finest run on the output grid, its summary recomputed from those rows, with ``block``."""
    from .analysis import summarize

    h, res = finest
    stride = max(1, int(round(out_dt / h)))
    channels = {k: v[::stride].copy() for k, v in res.channels.items()}
    summary = dict(res.summary)
    summary["dt"] = out_dt
    summary["steps"] = len(channels["t"]) - 1
    if levels:
        wall = sum(r.summary["timing"]["wall_time"] for _, r in levels)
        total = sum(r.summary["timing"]["wall_time_total"] for _, r in levels)
        summary["timing"] = {**summary["timing"], "wall_time": wall, "wall_time_total": total,
                             "us_per_step": wall / max(summary["steps"], 1) * 1e6,
                             "real_time_factor": float(channels["t"][-1]) / wall if wall > 0 else None,
                             "runs": [{"dt": x, "wall_time": r.summary["timing"]["wall_time_total"]}
                                      for x, r in levels]}
    if res.status in ("complete", "interrupted") and len(channels["t"]) >= 3:
        from .analysis import deck_acceleration_peak

        deck = {f"span{j}": deck_acceleration_peak(res.channels[f"span{j}.mid.acc"], h, stride=stride)[0]
                for j in range(1, setup.bridge.spans + 1)}  # low-passed on the run's own grid, then sampled
        fields = summarize(replace(setup, dt=out_dt), channels, res.parts.get("flights"), deck,
                           fine=(res.channels, h, stride))
        fields["warnings"] = list(summary.get("warnings") or []) + fields.get("warnings", [])  # the run's, kept
        summary.update(fields if fields["warnings"] else {k: v for k, v in fields.items() if k != "warnings"})
    summary["verification"] = block
    if notices:
        summary["warnings"] = list(summary.get("warnings") or []) + notices
    n = len(channels["t"]) - 1
    filtered = vf.filtered_rows(setup)
    deck = {k: v for k, v in _compared(setup, res, h, stride, n).items()
            if k in filtered}  # as compared (the same arrays, remembered by _grids): low-passed, then sampled
    return Result(channels, summary, parts={"deck_30hz": deck} if stride > 1 else {})


def reference_run(engine: str, setup, out, provenance, signals) -> Result:
    """The hybrid test's fully numerical reference: verified unless ``run.verify = "off"``; written to ``out``."""
    from .engines import make_engine
    from .run import simulate

    if setup.verify == "off":
        return simulate(make_engine(engine, setup), out, provenance, signals=signals,
                        extra_summary={"verification": {"mode": "off", "status": "skipped"}})
    res = run(setup, engine, provenance, signals=signals)
    if out is not None:
        from pathlib import Path

        Path(out).mkdir(parents=True, exist_ok=True)
        res.write_into(out)
        res.path = Path(out)
    return res


def skipped(summary: dict, why: str) -> None:
    """Mark a summary as not verified (``run.verify = "off"``, a paced run)."""
    summary["verification"] = {"mode": "off", "status": "skipped", "reason": why}


def numbers(summary: dict) -> tuple:
    """(governing estimated error in %, verified_dt in s) of a summary, or (None, None)."""
    v = summary.get("verification") or {}
    return (v.get("governing") or {}).get("error"), v.get("verified_dt")

