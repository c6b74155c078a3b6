"""What a sweep runs: ``--values`` lists, the grid of points, and one id per run.

A LIST is either comma-separated values or a range ``start:stop:step``:

>>> parse_values("80,100,120")
[80, 100, 120]
>>> parse_values("100:300:50")
[100, 150, 200, 250, 300]
>>> parse_values("0.1:0.35:0.1")  # stop 0.35 is off the grid: the range ends at 0.3
[0.1, 0.2, 0.3]
>>> parse_values("A1,A2")
['A1', 'A2']

A range includes ``stop`` when ``stop`` lands on the grid ``start + i step``; it is
computed in decimal arithmetic, so ``0:1:0.1`` ends exactly at 1.0 (eleven values).
Whole-number ranges give whole numbers, any decimal point or exponent gives floats.
Comma-separated items are read like ``--set`` values: numbers, ``true``/``false``,
TOML strings (``"none"``) or bare words (``A1``).

Runs are the Cartesian product of the ``--param`` axes (the last one varying fastest),
each repeated over ``--seeds N`` roughness realisations (``roughness.seed = 0 .. N-1``).
"""

from __future__ import annotations

import hashlib
import itertools
import math
import re
import tomllib
from dataclasses import dataclass, field
from decimal import ROUND_FLOOR, Decimal, InvalidOperation

from ..errors import SweepError

MAX_VALUES = 10_000  # per --values
MAX_RUNS = 100_000  # per sweep


def parse_values(text: str) -> list:
    """A ``--values`` LIST -> list of values (see the module docstring); SweepError if malformed."""
    src = text
    text = text.strip()
    where = f"--values '{src}'"
    if not text:
        raise SweepError(f"{where}: expected comma-separated values or start:stop:step")
    if ":" in text and "," not in text and not _quoted(text):
        values = _parse_range(text, where)
    else:
        values = []
        for i, item in enumerate(text.split(","), start=1):
            item = item.strip()
            if not item:
                raise SweepError(f"{where}: empty value at position {i}")
            values.append(_parse_item(item))
    seen = []
    for v in values:
        if any(_same(v, s) for s in seen):
            raise SweepError(f"{where}: value {format_value(v)} appears twice")
        seen.append(v)
    if len(values) > MAX_VALUES:
        raise SweepError(f"{where}: {len(values)} values, more than the limit of {MAX_VALUES}")
    return values


def _quoted(text: str) -> bool:
    return len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'"


def _parse_range(text: str, where: str) -> list:
    parts = [p.strip() for p in text.split(":")]
    if len(parts) != 3:
        raise SweepError(f"{where}: a range is start:stop:step, got {len(parts)} fields")
    nums = []
    for p in parts:
        try:
            d = Decimal(p)
        except InvalidOperation:
            raise SweepError(f"{where}: start, stop and step must be numbers, got '{p}'") from None
        if not d.is_finite():
            raise SweepError(f"{where}: start, stop and step must be finite numbers, got '{p}'")
        nums.append(d)
    start, stop, step = nums
    if step <= 0:
        raise SweepError(f"{where}: the step must be positive, got {parts[2]}")
    if stop < start:
        raise SweepError(f"{where}: stop {parts[1]} is below start {parts[0]}")
    count = int(((stop - start) / step).to_integral_value(rounding=ROUND_FLOOR)) + 1
    if count > MAX_VALUES:
        raise SweepError(f"{where}: {count} values, more than the limit of {MAX_VALUES}")
    whole = all(re.fullmatch(r"[+-]?\d+", p) for p in parts)
    grid = [start + i * step for i in range(count)]
    return [int(v) for v in grid] if whole else [float(v) for v in grid]


def _parse_item(item: str):
    if re.fullmatch(r"[+-]?\d+", item):
        return int(item)
    try:
        x = float(item)
    except ValueError:
        pass
    else:
        if math.isfinite(x):
            return x
    try:
        return tomllib.loads(f"v = {item}")["v"]
    except tomllib.TOMLDecodeError:
        return item


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    return a == b


def format_value(v) -> str:
    """A value as it appears in sweep.csv and messages: 100, 0.5, A1, true."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def toml_literal(v) -> str:
    """A value as the right-hand side of a ``--set section.key=value`` override (:func:`vbcs_mb.params.toml_literal`)."""
    from ..params import toml_literal as literal

    try:
        return literal(v)
    except ValueError as e:
        raise SweepError(str(e)) from None


def check_key(key: str) -> str:
    key = key.strip()
    section, dot, name = key.partition(".")
    if not dot or not section or not name or "." in name or "=" in key:
        raise SweepError(f"--param '{key}': expected section.key, e.g. run.speed_kmh")
    return key


@dataclass(frozen=True)
class Point:
    """One run of a sweep: its place in the grid, swept values, seed and overrides."""

    index: int
    values: tuple  # ((key, value), ...) in --param order
    seed: int | None  # roughness.seed set by --seeds, None = the scenario's own
    overrides: tuple  # every --set of this run: the base ones, then the swept ones
    digest: str = ""  # Scenario.digest() of the resolved run
    scenario_seed: int | None = None  # roughness.seed the run uses
    id: str = field(default="")


def expand(axes: list, seeds: int | None, base_overrides=()) -> list:
    """The grid: axes [(key, values), ...] x seeds -> [Point] (index, values, seed, overrides).

    >>> pts = expand([("run.speed_kmh", [100, 200]), ("vehicle.k", [1e6])], seeds=2)
    >>> [(p.values[0][1], p.seed) for p in pts]
    [(100, 0), (100, 1), (200, 0), (200, 1)]
    >>> pts[1].overrides
    ('run.speed_kmh=100', 'vehicle.k=1000000.0', 'roughness.seed=1')
    """
    keys = [k for k, _ in axes]
    n = math.prod(len(v) for _, v in axes) * (seeds or 1)
    if n > MAX_RUNS:
        raise SweepError(f"the grid has {n} runs, more than the limit of {MAX_RUNS}")
    out = []
    for combo in itertools.product(*[v for _, v in axes]):
        for s in range(seeds) if seeds else [None]:
            ov = list(base_overrides) + [f"{k}={toml_literal(v)}" for k, v in zip(keys, combo)]
            if s is not None:
                ov.append(f"roughness.seed={s}")
            out.append(Point(len(out), tuple(zip(keys, combo)), s, tuple(ov)))
    return out


def run_id(point: Point, digest: str, engine: str) -> str:
    """A readable, content-addressed directory name: ``speed_kmh=100_seed=0-<10 hex>``.

    The hash covers the resolved scenario (its digest) and the engine, so the same run
    always gets the same id, whatever the order or extent of the grid it belongs to.
    """
    h = hashlib.sha256(f"{digest}|{engine}".encode()).hexdigest()[:10]
    parts = [f"{k.split('.', 1)[1]}={format_value(v)}" for k, v in point.values]
    if point.seed is not None:
        parts.append(f"seed={point.seed}")
    slug = re.sub(r"[^A-Za-z0-9._=+-]", "-", "_".join(parts))[:80] or "run"
    return f"{slug}-{h}"
