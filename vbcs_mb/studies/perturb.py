"""Robustness runs: a hybrid test repeated over random draws of the lab's parameters.

As the RTHS benchmark does (Silva et al. 2020: each evaluation is repeated with the
plant's parameters drawn around their nominal values), ``vbcs hybrid --perturb N`` runs
N draws and reports each criterion's spread. The ranges are data, in the scenario's
``[perturb]`` section: a dotted scenario key and its ``[low, high]``, drawn uniformly, or its
normal distribution (the benchmark's form; a draw outside the key's rule is drawn again)::

    [perturb]
    "hybrid.servo_leakage" = [0.76e-12, 4.02e-12]   # m^3/(s Pa)
    "vehicle.k" = [1.478e6, 1.712e6]                # N/m
    "hybrid.vrths_beta1" = {dist = "normal", mean = 425.0, sigma = 3.3}

``--perturb`` alone runs 20 draws, the benchmark's least.

(``--set 'perturb.vehicle.k=[1.4e6, 1.8e6]'`` works too.) Any numeric (float) key can be
perturbed; the actuator's and the specimen's are the point. A vehicle key perturbs the
whole vehicle model, so the fully numerical reference of each draw is the same vehicle
(as the benchmark keeps its reference and its numerical substructure consistent with the
perturbed specimen). The benchmark draws its parameters from normal distributions with
the standard deviations of its F1_input_file.m; a uniform draw of half-width sqrt(3)
sigma has the same variance, which is how the shipped uniform ranges are set (docs/actuator-csi.md).

The draws and their plan are :mod:`vbcs_mb.studies.draws`'s; the ranges are validated with
the scenario (:mod:`vbcs_mb.scenario.ranges`). This module runs them and reports the spread.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import VbcsError
from ..scenario.ranges import SECTION

__all__ = ["spread", "perturbed", "spread_table"]


def spread(rows, names) -> dict:
    """{name: {n, mean, std, min, max}} over the rows (dicts) whose value is a finite number.

    std is the sample standard deviation (ddof = 1; 0 for one value), as the benchmark's
    summary of its perturbed runs (mean and standard deviation per criterion).

    >>> spread([{"J2": 1.0}, {"J2": 3.0}, {"J2": None}], ["J2"])["J2"]
    {'n': 2, 'mean': 2.0, 'std': 1.4142135623730951, 'min': 1.0, 'max': 3.0}
    """
    out = {}
    for name in names:
        v = []
        for r in rows:
            x = r.get(name)
            try:
                x = float(x)
            except (TypeError, ValueError):
                continue
            if math.isfinite(x):
                v.append(x)
        a = np.array(v)
        out[name] = {"n": int(a.size), "mean": float(a.mean()) if a.size else None,
                     "std": float(a.std(ddof=1)) if a.size > 1 else (0.0 if a.size else None),
                     "min": float(a.min()) if a.size else None, "max": float(a.max()) if a.size else None}
    return out


# ------------------------------------------------------------------ the runs

DEFAULT_DRAWS = 20  # the benchmark asks for at least 20 perturbed runs per case (Silva et al. 2020, Sec. 3.4)
CRITERIA = ("J1_ms", "J2", "J3", "J4", "J5", "J6", "J8", "rmsd_midspan")


def perturbed(scenario, n: int, seed: int = 0, overrides=(), engine="handcoded", out="results/perturb",
              workers=None, scheduler=None, progress=False) -> dict:
    """N hybrid runs over draws of the scenario's [perturb] ranges, on the sweep machinery.

    Writes ``out/sweep.csv`` (one row per draw), ``out/runs/<id>/`` (each run's files) and
    ``out/perturb.json`` (the ranges, seed and each criterion's spread); returns the latter
    with the rows. Runs are resumable and parallel like any sweep (``workers``, ``scheduler``).
    """
    import os
    from pathlib import Path

    from ..output import write_summary
    from ..sweep.core import run_sweep
    from .draws import plan_draws

    if workers is not None and workers < 0:
        raise VbcsError(f"--workers: expected a whole number >= 0, got {workers}")
    if not any(o.split("=", 1)[0].strip() == "hybrid.loop_check" for o in overrides):
        overrides = [*overrides, 'hybrid.loop_check="nominal"']  # each draw checks its own loop; the box is the study
    plan = plan_draws(scenario, n, seed, overrides, engine, out)
    res = run_sweep(plan, workers=workers if workers is not None else (os.cpu_count() or 1), scheduler=scheduler,
                    progress=progress)
    rows = [{**dict(p.values), **res.rows[p.index], "draw": p.index} for p in plan.points if p.index in res.rows]
    ok = [r for r in rows if r["status"] == "ok"]
    report = {"scenario": str(plan.scenario), "engine": engine, "seed": seed, "draws": n, "set": list(overrides),
              "ranges": {k: v if isinstance(v, dict) else list(v) for k, v in load_ranges(plan).items()},
              "completed": len(ok),
              "failed": [{"draw": r["draw"], "error": r["error"]} for r in rows if r["status"] == "failed"],
              "interrupted": res.interrupted, "spread": spread(ok, CRITERIA)}
    Path(out).mkdir(parents=True, exist_ok=True)
    write_summary(Path(out) / "perturb.json", report)
    return {**report, "rows": rows, "csv": str(res.csv)}


def load_ranges(plan) -> dict:
    from ..scenario.loader import load

    return {k: v if isinstance(v, dict) else tuple(v)
            for k, v in load(plan.scenario, plan.overrides).section(SECTION).items()}


def spread_table(report: dict) -> str:
    """The spread as a markdown table (criterion | mean | std | min | max)."""
    lines = ["| criterion | n | mean | std | min | max |", "| --- | --- | --- | --- | --- | --- |"]
    for name, s in report["spread"].items():
        cells = ["" if s[k] is None else f"{s[k]:.3f}" for k in ("mean", "std", "min", "max")]
        lines.append(f"| {name} | {s['n']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
