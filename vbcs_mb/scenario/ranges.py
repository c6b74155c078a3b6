"""The ``[perturb]`` section: ranges of scenario keys to draw (``vbcs hybrid --perturb N``).

A dotted scenario key and its ``[low, high]`` (drawn uniformly) or
``{dist = "normal", mean = m, sigma = s}`` (drawn normally, as the RTHS benchmark draws its
perturbed plants; a draw outside the key's rule is drawn again), checked against the key tables
like any other value; the draws and their runs are :mod:`vbcs_mb.studies.draws` and
:mod:`vbcs_mb.studies.perturb`.
"""

from __future__ import annotations

import difflib

from ..errors import ScenarioError
from ..params import check_value

SECTION = "perturb"


def check_ranges(raw, tables: dict, path) -> dict:
    """Validate a ``[perturb]`` table against the scenario's key tables {section: {key: Param}}.

    Returns {key: (low, high) or {"dist": "normal", "mean": m, "sigma": s}} with floats, keys
    sorted; every problem is a ScenarioError naming ``perturb.<key>`` and what was expected.
    """
    if not isinstance(raw, dict):
        raise ScenarioError(path, f"[{SECTION}]", "expected a table of \"section.key\" = [low, high]")
    out = {}
    for key in sorted(raw):
        where = f"{SECTION}.{key}"
        section, dot, name = key.partition(".")
        if not dot or section not in tables or section == SECTION:
            raise ScenarioError(path, where, "expected a scenario key \"section.key\", e.g. \"vehicle.k\"")
        if name not in tables[section]:
            close = difflib.get_close_matches(name, list(tables[section]), n=1)
            hint = f", did you mean '{section}.{close[0]}'?" if close else ""
            raise ScenarioError(path, where, f"unknown key {key!r}{hint}")
        p = tables[section][name]
        if p.kind != "float":
            raise ScenarioError(path, where, f"only a number can be drawn; {key} is a {p.kind} key")
        value = raw[key]
        if isinstance(value, dict):
            out[key] = _normal(value, p, path, where)
            continue
        if (not isinstance(value, list) or len(value) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise ScenarioError(path, where, f"expected [low, high] in {p.unit} or {{dist = \"normal\", mean = ..., "
                                             f"sigma = ...}}, got {value!r}")
        low, high = (check_value(path, where, v, p) for v in value)
        if not low <= high:
            raise ScenarioError(path, where, f"expected low <= high, got [{low!r}, {high!r}]")
        out[key] = (low, high)
    return out


def _normal(value: dict, p, path, where) -> dict:
    """``{dist = "normal", mean = m, sigma = s}``: m within the key's rule, s > 0 in its unit."""
    if value.get("dist") != "normal" or set(value) != {"dist", "mean", "sigma"}:
        raise ScenarioError(path, where, f"expected {{dist = \"normal\", mean = ..., sigma = ...}} (in {p.unit}), "
                                         f"got {value!r}")
    mean = check_value(path, f"{where}.mean", value["mean"], p)
    sigma = value["sigma"]
    if isinstance(sigma, bool) or not isinstance(sigma, (int, float)) or not (0 < sigma < float("inf")):
        raise ScenarioError(path, f"{where}.sigma", f"expected a positive number in {p.unit}, got {sigma!r}")
    return {"dist": "normal", "mean": mean, "sigma": float(sigma)}
