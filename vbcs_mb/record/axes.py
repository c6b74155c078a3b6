"""Axis ranges a time-series view is legible with, at the 1600 x 1000 window the blueprint is laid out for.

rerun 0.46 labels a plot's axes at powers of ten only (``egui_plot``'s log grid; its duration axis at
1 ms, 10 ms, 100 ms, 1 s, 10 s, 1 min, ...), and shows a label only where neighbouring labels are far
enough apart: about 60 px on the time axis (full contrast from 80 px), about 20 px on the value axis
(full contrast from 30 px). So a narrow plot of a short test shows "+0s, +1s" and nothing between, and
a value axis whose data span 1.2 decades of ticks shows two labels ("0", "-10") where a span of 13 shows
fourteen. The blueprint therefore

- gives each time-series view a width whose time axis has at least three labels
  (:func:`time_labels`: fewer columns for a short test), and
- gives each value axis an explicit range (:func:`value_range`) around the data, widened to three
  ticks of the decade whose labels are :data:`TICK_PX` apart or more.

Worked example: Case 2's car bodies span -13.1 ... 7.8 mm (20.9 mm). At the 270 px of a plot in the
bottom half, a 1 mm tick is 280 / 22 = 13 px (no labels), a 10 mm tick 130 px but only two of them;
``value_range(-13.1, 7.8)`` = (-19.15, 13.85): 33 mm, labels -10, 0, 10.
"""

from __future__ import annotations

import math

TIME_PX = 61.0  # px between time labels for rerun to draw them (its threshold is 60; light grey up to 80)
TICK_PX = 22.0  # px between value labels (rerun's threshold is 20)
PLOT_HEIGHT = 280.0  # px: the plot area of a view in the blueprint's bottom half, two views per column
PLOT_MARGIN = 30.0  # px of a view's width taken by its value axis and borders (measured: 25 of 800)
TIME_PAD = 0.035  # the time axes run to (1 + TIME_PAD) t_end: a label on a tick near the end is not cut off


def time_labels(t_end: float, width: float) -> int:
    """How many time labels rerun draws on a ``width`` px plot of ``[0, t_end]`` s (powers of ten).

    >>> time_labels(1.21, 480), time_labels(1.21, 780), time_labels(5.79, 480)
    (2, 13, 6)
    """
    if not t_end > 0:
        return 0
    for step in (1e-3, 1e-2, 1e-1, 1.0, 10.0, 60.0, 600.0, 3600.0):
        if step * (width - PLOT_MARGIN) / t_end >= TIME_PX:
            return int(math.floor(t_end / step + 1e-9)) + 1
    return 1


def value_range(lo: float, hi: float, height: float = PLOT_HEIGHT, ticks: int = 3, pad: float = 0.04):
    """``(lo', hi')`` around ``[lo, hi]`` (padded by ``pad`` of the span each side) on which rerun labels at
    least ``ticks`` values of one decade ``d``, ``TICK_PX`` or more apart on a ``height`` px axis.

    d is the smallest power of ten with at most ``height / TICK_PX`` steps over the padded span D; the
    range is max(D, ticks d), centred on the data. None for no data (rerun's own range then).

    >>> value_range(-13.1, 7.8)   # mm: labels -10, 0, 10
    (-19.15, 13.85)
    >>> value_range(47.4, 67.2)   # kN: labels 50, 60, 70
    (40.8, 73.8)
    """
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi < lo:
        return None
    span = hi - lo
    if span <= 0:
        span = abs(hi) * 0.1 or 1.0
    span *= 1 + 2 * pad
    steps = max(height / TICK_PX, ticks)
    d = 10.0 ** math.ceil(math.log10(span / steps) - 1e-12)
    width = max(span, (ticks + 0.3) * d)  # the ticks clear of the plot's edges
    mid = 0.5 * (lo + hi)
    return mid - 0.5 * width, mid + 0.5 * width
