"""One canonical way to declare a parameter: default, unit, meaning, type and rule.

Scenario sections and model scripts both declare their keys with :class:`Param`;
the loader validates values against these tables (see ``vbcs_mb.scenario``) with
:func:`check_value`, the one place a value is checked.

>>> check_value("demo.toml", "run.speed_kmh", 100, Param(100.0, "km/h", "speed", "float", "positive"))
100.0
>>> check_value("demo.toml", "run.speed_kmh", -1, Param(100.0, "km/h", "speed", "float", "positive"))
Traceback (most recent call last):
...
vbcs_mb.errors.ScenarioError: demo.toml: run.speed_kmh: expected a positive number in km/h, got -1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import ScenarioError

KINDS = ("float", "int", "bool", "str", "floats", "float|auto", "choice")
RULES = ("", "positive", "nonneg", "fraction")  # a choice's rule lists its options instead: "a|b|c"


@dataclass(frozen=True)
class Param:
    default: Any
    unit: str
    doc: str
    kind: str = "float"  # float, int, bool, str, strs, floats, float|auto, choice
    rule: str = ""  # positive, nonneg, fraction, or "a|b|c" for a choice


#: every number of a scenario or a vehicle is 0 or of magnitude 1e-30 to 1e30: far beyond any
#: physical value in SI units, and products of ten of them stay within double precision
MAGNITUDE = 1e30


def unusable(x: float, zero=True) -> str | None:
    """What a float would need to be (for an "expected ..." message), or None when it is usable."""
    if not math.isfinite(x):
        return "a finite number"
    if abs(x) > MAGNITUDE:
        return f"a number of magnitude at most {MAGNITUDE:g}"
    if x != 0 and abs(x) < 1 / MAGNITUDE:
        return ("0 or " if zero else "") + f"a number of magnitude at least {1 / MAGNITUDE:g}"
    return None


def check_value(path, key: str, value, p: Param):
    """Coerce and check one value against its Param; raise a ScenarioError that says what was expected."""
    kind, rule = p.kind, p.rule
    rule, _, cap = rule.partition("<=") if kind != "choice" else (rule, "", "")  # "positive<=2": at most 2

    def bad(expected):
        raise ScenarioError(path, key, f"expected {expected}, got {_shown(value)}")

    if kind == "float|auto":
        if value == "auto":
            return value
        kind = "float"
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            bad(f"a number in {p.unit}" + (' or "auto"' if p.kind == "float|auto" else ""))
        value = _float(value)
        if unusable(value, zero=rule != "positive"):
            bad(unusable(value, zero=rule != "positive"))
    elif kind == "int":
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
            bad("a whole number")
        value = int(value)
    elif kind == "bool":
        if not isinstance(value, bool):
            bad("true or false")
    elif kind == "str":
        if not isinstance(value, str):
            bad("a string")
    elif kind == "choice":
        options = rule.split("|")
        fixed = value.upper() if isinstance(value, str) and value.upper() in options else value
        if fixed not in options:
            bad("one of " + ", ".join(options))
        return fixed
    elif kind == "strs":
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) for x in value):
            bad("a list of strings")
        return list(value)
    elif kind == "floats":
        if not isinstance(value, list) or not value or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in value
        ):
            bad(f"a non-empty list of numbers in {p.unit}")
        value = [_float(x) for x in value]
        wrong = next((unusable(x, zero=rule != "positive") for x in value if unusable(x)), None)
        if wrong:
            bad(f"a list of finite numbers in {p.unit}" if wrong == "a finite number" else
                f"a list of numbers in {p.unit}, each {wrong}")
        if rule == "positive" and min(value) <= 0:
            bad("positive numbers")
        return value
    if rule == "positive" and not value > 0:
        bad(f"a positive {'number' if kind == 'float' else 'whole number'}" + (f" in {p.unit}" if p.unit != "-" else ""))
    if rule == "nonneg" and not value >= 0:
        bad("a number >= 0")
    if rule == "fraction" and not 0 <= value < 1:
        bad("a number in [0, 1)")
    if cap and not value <= float(cap):
        bad(f"at most {cap} {p.unit}".rstrip(" -"))
    return value


def _float(x) -> float:
    """float(x); an integer too large for a float becomes inf (and fails the finiteness check)."""
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _shown(value, limit=60) -> str:
    """repr(value), shortened to one readable piece of a line."""
    try:
        text = repr(value)
    except ValueError:  # an integer beyond Python's str conversion limit
        text = "an integer of more than 4300 digits"
    return text if len(text) <= limit else text[:limit] + "..."


def toml_literal(v) -> str:
    """A value as the right-hand side of a ``--set section.key=value`` override (TOML).

    >>> toml_literal(140.0), toml_literal("C"), toml_literal([1, 2.5]), toml_literal(True)
    ('140.0', '"C"', '[1, 2.5]', 'true')
    """
    import json

    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    raise ValueError(f"cannot pass {v!r} as a scenario value")

