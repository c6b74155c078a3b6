"""A sweep whose points are random draws of scenario keys: the plan behind ``vbcs hybrid --perturb N``.

The points are :func:`vbcs_mb.studies.perturb.draws` of the scenario's ``[perturb]``
ranges, each a ``vbcs hybrid`` run (sweep kind "hybrid"): the same executors, resumable
``runs/<id>/`` directories and ``sweep.csv`` (drawn keys as columns, then the benchmark's
criteria, see :data:`vbcs_mb.sweep.worker.HYBRID_METRICS`) as any sweep.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .core import Plan
from .grid import Point, SweepError


def draw_id(index: int, digest: str, engine: str) -> str:
    """``draw=3-<10 hex>``: the draw's number and a hash of its resolved scenario and engine."""
    return f"draw={index}-" + hashlib.sha256(f"{digest}|{engine}|hybrid".encode()).hexdigest()[:10]


def plan_draws(scenario, n: int, seed: int = 0, overrides=(), engine="handcoded", out="results/perturb",
               drop_timeseries=False) -> Plan:
    """Validate every draw (each is loaded as a scenario) and give each run its id."""
    from ..scenario.loader import load, parse_override
    from ..studies.perturb import draws
    from ..studies.perturb import overrides as as_overrides

    scenario = Path(scenario).resolve()
    base = load(scenario, list(overrides))
    ranges = {k: tuple(v) for k, v in base.section("perturb").items()}
    if not ranges:
        raise SweepError(f"{scenario}: --perturb needs ranges: a [perturb] section of \"section.key\" = [low, high], "
                         "e.g. \"vehicle.k\" = [1.48e6, 1.71e6]")
    set_keys = {".".join(parse_override(scenario, o)[:2]) for o in overrides}
    for k in ranges:
        if k in set_keys:
            raise SweepError(f"--set {k} is also drawn by [perturb]: drop one of them")
    keys = sorted(ranges)
    points = []
    for i, d in enumerate(draws(ranges, n, seed)):
        ov = tuple(overrides) + tuple(as_overrides(d))
        s = load(scenario, list(ov))
        digest = s.digest()
        points.append(Point(i, tuple((k, d[k]) for k in keys), None, ov, digest, s["roughness.seed"],
                            draw_id(i, digest, engine)))
    return Plan(scenario, engine, Path(out), keys, points, list(overrides), None, drop_timeseries, kind="hybrid")
