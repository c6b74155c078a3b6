"""Colours and scales of a recording: one colour per car in every view, 1-2-5 scale factors.

>>> nice(453.0), nice(81.0), nice_floor(81.0), nice_floor(0.7)
(500.0, 100.0, 50.0, 0.5)
>>> car_color(1) == CAR_COLORS[0], car_color(len(CAR_COLORS) + 1) == CAR_COLORS[0]
(True, True)
"""

from __future__ import annotations

import math

import numpy as np

GEOMETRY_RATE = 50.0  # Hz: side-view frames per simulated second

# one hue per car (tab10 without its red, which marks the lab's actuators); repeats after nine cars
CAR_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (148, 103, 189), (140, 86, 75), (227, 119, 194),
              (188, 189, 34), (23, 190, 207), (127, 127, 127)]
# spans: a dark sequential palette (viridis, 0..0.85), so a span is never mistaken for a car
_SPAN_STOPS = np.array([(68, 1, 84), (59, 82, 139), (33, 145, 140), (94, 201, 98), (170, 220, 50)], dtype=float)
DECK, UNDEFORMED, GROUND, SURFACE, SPRING = (30, 60, 140), (190, 190, 190), (120, 120, 120), (150, 105, 50), \
    (160, 160, 160)
ACTUATOR = (214, 39, 40)
TARGET, COMMAND, MEASURED, LIMIT = (90, 90, 90), (255, 127, 14), (214, 39, 40), (200, 160, 160)
LIMIT_35, LIMIT_5 = (200, 30, 30), (120, 120, 120)  # EN 1990 A2 deck acceleration limits: ballasted, direct fastening
MAX_LEGEND = 6  # series per plot that a legend shows without cutting them off


def car_color(k: int) -> tuple:
    """RGB of car k (from 1)."""
    return CAR_COLORS[(int(k) - 1) % len(CAR_COLORS)]


def shades(rgb, n: int) -> list:
    """n shades of one colour, dark to light (front to back of a car's bogies or wheels); one: the colour itself."""
    if n <= 1:
        return [tuple(rgb)] * n
    c = np.asarray(rgb, dtype=float)
    out = []
    for f in np.linspace(-0.45, 0.45, n):
        v = c * (1 + f) if f < 0 else c + (255 - c) * f
        out.append(tuple(int(round(x)) for x in np.clip(v, 0, 255)))
    return out


def span_colors(n: int) -> list:
    """n colours for spans 1..n along the sequential span palette."""
    s = np.linspace(0, len(_SPAN_STOPS) - 1, max(n, 1))
    i = np.minimum(np.floor(s).astype(int), len(_SPAN_STOPS) - 2)
    f = (s - i)[:, None]
    rgb = (1 - f) * _SPAN_STOPS[i] + f * _SPAN_STOPS[i + 1]
    return [tuple(int(round(x)) for x in row) for row in rgb][:n]


def nice(x: float) -> float:
    """The 1-2-5 number nearest to x on a log scale: nice(453) = 500, nice(81) = 100, nice(30.3) = 20."""
    if not x > 0:
        return 1.0
    e = math.floor(math.log10(x))
    return min((m * 10.0**k for k in (e - 1, e, e + 1) for m in (1, 2, 5)), key=lambda c: abs(math.log(c / x)))


def nice_floor(x: float) -> float:
    """The largest 1-2-5 number not above x (x > 0): nice_floor(81) = 50, nice_floor(100) = 100."""
    if not x > 0:
        return 1.0
    e = math.floor(math.log10(x))
    return max(m * 10.0**k for k in (e - 1, e) for m in (1, 2, 5) if m * 10.0**k <= x * (1 + 1e-12))
