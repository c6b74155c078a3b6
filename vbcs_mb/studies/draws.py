"""A sweep whose points are random draws of scenario keys: the plan behind ``vbcs hybrid --perturb N``.

The points are :func:`draws` of the scenario's ``[perturb]`` ranges (uniform in ``[low, high]``,
or normal: ``{dist = "normal", mean = m, sigma = s}``), each a ``vbcs hybrid``
run (sweep kind "hybrid"): the same executors, resumable ``runs/<id>/`` directories and
``sweep.csv`` (drawn keys as columns, then the benchmark's criteria, see
:data:`vbcs_mb.sweep.worker.HYBRID_METRICS`) as any sweep.

Draw i comes from its own generator, ``numpy.random.default_rng([seed, i])``, so a draw
does not depend on how many are made: 20 draws extend 10 without changing them, and a
sweep of draws resumes like any other.

>>> r = {"vehicle.k": (1.0, 2.0), "hybrid.servo_leakage": (0.0, 1e-12)}
>>> d = draws(r, 2, seed=7)
>>> [sorted(x) for x in d]
[['hybrid.servo_leakage', 'vehicle.k'], ['hybrid.servo_leakage', 'vehicle.k']]
>>> d == draws(r, 3, seed=7)[:2]
True
>>> as_overrides({"vehicle.k": 1.5, "hybrid.servo_leakage": 2e-12})
['hybrid.servo_leakage=2e-12', 'vehicle.k=1.5']
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from ..errors import ScenarioError, VbcsError
from ..params import check_value
from ..scenario.schema import SECTIONS
from ..sweep.core import Plan
from ..sweep.grid import Point, SweepError, toml_literal

MAX_DRAWS = 10_000


def draw_id(index: int, digest: str, engine: str) -> str:
    """``draw=3-<10 hex>``: the draw's number and a hash of its resolved scenario and engine."""
    return f"draw={index}-" + hashlib.sha256(f"{digest}|{engine}|hybrid".encode()).hexdigest()[:10]


def plan_draws(scenario, n: int, seed: int = 0, overrides=(), engine="handcoded", out="results/perturb",
               drop_timeseries=False) -> Plan:
    """Validate every draw (each is loaded as a scenario) and give each run its id."""
    from ..scenario.loader import load, parse_override

    scenario = Path(scenario).resolve()
    base = load(scenario, list(overrides))
    ranges = {k: dict(v) if isinstance(v, dict) else tuple(v) for k, v in base.section("perturb").items()}
    if not ranges:
        raise SweepError(f"{scenario}: --perturb needs ranges: a [perturb] section of \"section.key\" = [low, high] "
                         "or {dist = \"normal\", mean = ..., sigma = ...}, e.g. \"vehicle.k\" = [1.48e6, 1.71e6]")
    set_keys = {".".join(parse_override(scenario, o)[:2]) for o in overrides}
    for k in ranges:
        if k in set_keys:
            raise SweepError(f"--set {k} is also drawn by [perturb]: drop one of them")
    keys = sorted(ranges)
    points = []
    for i, d in enumerate(draws(ranges, n, seed, accept=lambda k, v: accepts(base, k, v))):
        ov = tuple(overrides) + tuple(as_overrides(d))
        s = load(scenario, list(ov))
        digest = s.digest()
        points.append(Point(i, tuple((k, d[k]) for k in keys), None, ov, digest, s["roughness.seed"],
                            draw_id(i, digest, engine)))
    return Plan(scenario, engine, Path(out), keys, points, list(overrides), None, drop_timeseries, kind="hybrid")


def accepts(scenario, key: str, value: float) -> bool:
    """Whether ``value`` passes the rule of the scenario's ``key`` ("section.key")."""
    section, _, name = key.partition(".")
    p = scenario.model.parameters[name] if section == "vehicle" else SECTIONS[section][name]
    try:
        check_value(scenario.path, key, value, p)
    except ScenarioError:
        return False
    return True


def draws(ranges: dict, n: int, seed: int = 0, accept=None) -> list[dict]:
    """n draws {key: value}; draw i from default_rng([seed, i]), the keys in sorted order.

    A key's spec is ``(low, high)`` (uniform) or ``{"dist": "normal", "mean": m, "sigma": s}``
    (the RTHS benchmark's form). ``accept(key, value) -> bool``: a normal value it refuses (outside
    the key's rule: a negative stiffness) is drawn again from the same generator (a truncated normal).

    >>> d = draws({"k": {"dist": "normal", "mean": 1.0, "sigma": 0.1}}, 400, seed=1)
    >>> v = np.array([x["k"] for x in d]); round(float(v.mean()), 2), round(float(v.std()), 2)
    (1.0, 0.1)
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= MAX_DRAWS:
        raise VbcsError(f"--perturb: expected a whole number of draws in 1..{MAX_DRAWS}, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise VbcsError(f"--perturb-seed: expected a whole number >= 0, got {seed!r}")
    if not ranges:
        raise VbcsError("nothing to perturb: the scenario has no [perturb] ranges")
    keys = sorted(ranges)
    out = []
    for i in range(int(n)):
        rng = np.random.default_rng([int(seed), i])
        out.append({k: _draw(rng, k, ranges[k], accept) for k in keys})
    return out


def _draw(rng, key, spec, accept) -> float:
    if not isinstance(spec, dict):
        return float(rng.uniform(*spec))
    for _ in range(1000):
        v = float(rng.normal(spec["mean"], spec["sigma"]))
        if accept is None or accept(key, v):
            return v
    raise VbcsError(f"perturb.{key}: 1000 normal draws about {spec['mean']:g} (sigma {spec['sigma']:g}) all fell "
                    "outside the key's rule: narrow sigma")


def as_overrides(draw: dict) -> list[str]:
    """A draw as ``--set`` overrides (keys sorted)."""
    return [f"{k}={toml_literal(float(v))}" for k, v in sorted(draw.items())]
