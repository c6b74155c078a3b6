"""The train's motion along the track: position s(t) and speed v(t) of the front contact.

One law, made once in the :class:`~vbcs_mb.setup.Setup` (``setup.law``), serves every consumer:
both engines, the static crawl, the modal fast path, the accuracy pre-checks, the resource
estimate and the summary. The law is piecewise constant acceleration: segment i starts at
time ``t_i`` at position ``s_i`` with speed ``v_i`` and accelerates at ``a_i`` (m/s^2) until
the next segment starts; the last runs on for ever::

    s(t) = s_i + v_i tau + a_i tau^2 / 2,   v(t) = v_i + a_i tau,   tau = t - t_i,  t_i <= t < t_i+1

At t = 0 the front contact is at the bridge entry, s(0) = 0. A constant speed V is one segment
(0, 0, V, 0), whose s(t) = 0 + V t + 0 is V t bit for bit (the results of constant-speed runs
do not change). ``run.acceleration`` a from the entry speed v0 is one segment, or two when a
braking train comes to rest at t = v0 / |a|, s = v0^2 / (2 |a|): brakes stop a train, they do
not reverse it, so it stands there for the rest of the run (v = 0, a = 0). A tabulated
``run.speed_profile`` (``t,v`` rows, linear in between) is one segment per interval.

The compiled kernels get the segments as a table (:meth:`Motion.table`, 4 rows) and evaluate it
with :func:`vbcs_mb.engines.coupling.travel`, the same arithmetic as :meth:`Motion.position`.

>>> m = Motion.accelerating(20.0, -4.0)        # 72 km/h, braking at 4 m/s^2: rest after 5 s, 50 m
>>> float(m.position(2.0)), float(m.speed(2.0)), float(m.position(9.0)), float(m.speed(9.0))
(32.0, 12.0, 50.0, 0.0)
>>> m.time_at(50.0), m.time_at(50.1), m.rest
(5.0, inf, (5.0, 50.0))
>>> m.speed_range(3.0)
(8.0, 20.0)
"""

from __future__ import annotations

import math

import numpy as np


class Motion:
    """Piecewise constant acceleration: segment starts ``t`` (s, increasing, t[0] = 0), positions
    ``s`` (m), speeds ``v`` (m/s, >= 0) and accelerations ``a`` (m/s^2); see the module docstring."""

    def __init__(self, t, s, v, a, kind="tabulated"):
        self.kind = kind  # "constant speed", "constant acceleration" or "tabulated" (the summary's law)
        self.t, self.s, self.v, self.a = (np.asarray(x, dtype=float).copy() for x in (t, s, v, a))
        for x in (self.t, self.s, self.v, self.a):
            x.setflags(write=False)
        self._rows = tuple(x.tolist() for x in (self.t, self.s, self.v, self.a))

    @classmethod
    def constant(cls, speed: float) -> Motion:
        return cls([0.0], [0.0], [float(speed)], [0.0], "constant speed")

    @classmethod
    def accelerating(cls, v0: float, a: float) -> Motion:
        """Speed v0 (m/s) at t = 0, then acceleration a (m/s^2); braking (a < 0) ends at rest."""
        v0, a = float(v0), float(a)
        if a == 0:
            return cls.constant(v0)
        if a > 0:
            return cls([0.0], [0.0], [v0], [a], "constant acceleration")
        t_stop = v0 / -a
        return cls([0.0, t_stop], [0.0, v0 * v0 / (-2.0 * a)], [v0, 0.0], [a, 0.0], "constant acceleration")

    @classmethod
    def tabulated(cls, t, v) -> Motion:
        """Speeds v (m/s, >= 0) at times t (s; t[0] = 0, increasing), linear in between, constant after."""
        t, v = np.asarray(t, dtype=float), np.asarray(v, dtype=float)
        dt = np.diff(t)
        a = np.append(np.diff(v) / dt, 0.0)
        s = np.concatenate([[0.0], np.cumsum(0.5 * (v[:-1] + v[1:]) * dt)])
        return cls(t, s, v, a)

    @classmethod
    def from_csv(cls, path, key: str = "run.speed_profile") -> Motion:
        """The tabulated law of a CSV file with header exactly ``t,v`` (s, m/s), one point per line:
        t from 0, strictly increasing, v >= 0 (a train that brakes comes to rest; it never reverses).
        Every problem is one :class:`~vbcs_mb.errors.ScenarioError` naming the file, the key and the line."""
        from .errors import ScenarioError
        from .roughness import csv_rows

        def bad(message):
            return ScenarioError(path, key, message)

        rows = csv_rows(path, bad)
        header = [c.strip() for c in rows[0][1]] if rows else []
        if header != ["t", "v"]:
            raise bad(f"header must be exactly 't,v' (s, m/s), got '{','.join(header)}'")
        points = []
        for line, row in rows[1:]:
            if len(row) != 2:
                raise bad(f"line {line}: expected 2 cells 't,v', got {len(row)}")
            try:
                t, v = float(row[0]), float(row[1])
            except ValueError:
                t = v = math.nan
            if not (math.isfinite(t) and math.isfinite(v)):
                raise bad(f"line {line}: expected two finite numbers, got '{','.join(c.strip() for c in row)}'")
            if v < 0:
                raise bad(f"line {line}: expected a speed >= 0 m/s, got {v:g} at t = {t:g} s (a train brakes to "
                          "rest, it does not reverse)")
            if points and not t > points[-1][0]:
                raise bad(f"line {line}: t must be strictly increasing, got {t:g} s after {points[-1][0]:g} s")
            if not points and t != 0:
                raise bad(f"line {line}: the first row must be at t = 0 (the front contact's entry), got {t:g} s")
            points.append((t, v))
        if len(points) < 2:
            raise bad(f"need at least 2 data rows, got {len(points)}")
        if max(v for _, v in points) <= 0:
            raise bad("expected a speed above 0 somewhere (the train never moves)")
        t, v = np.array(points).T
        return cls.tabulated(t, v)

    # --- evaluation ------------------------------------------------------------------
    def _segment(self, t):
        return np.maximum(np.searchsorted(self.t, t, side="right") - 1, 0)

    def position(self, t):
        """s(t) (m) of the front contact; the kernels' :func:`~vbcs_mb.engines.coupling.travel`."""
        i = self._segment(t)
        tau = np.asarray(t, dtype=float) - self.t[i]
        return self.s[i] + self.v[i] * tau + 0.5 * self.a[i] * tau * tau

    def at(self, t: float) -> float:
        """s(t) (m) of one time, in Python floats: the same arithmetic as :meth:`position`, without numpy."""
        t0, s0, v0, a0 = self._rows
        i = 0
        while i + 1 < len(t0) and t >= t0[i + 1]:
            i += 1
        tau = t - t0[i]
        return s0[i] + v0[i] * tau + 0.5 * a0[i] * tau * tau

    def speed(self, t):
        """v(t) (m/s)."""
        i = self._segment(t)
        return self.v[i] + self.a[i] * (np.asarray(t, dtype=float) - self.t[i])

    def time_at(self, x: float) -> float:
        """The first time (s) at which the front has travelled x >= 0 m; inf if it never does."""
        x = float(x)
        for i in range(self.t.size):
            end = self.s[i + 1] if i + 1 < self.t.size else math.inf
            if x > end:
                continue
            d, v, a = x - self.s[i], self.v[i], self.a[i]
            if d <= 0:
                return float(self.t[i])
            disc = v * v + 2.0 * a * d
            if disc < 0 or (a == 0 and v == 0):
                return math.inf
            return float(self.t[i] + 2.0 * d / (v + math.sqrt(disc)))  # s_i + v tau + a tau^2 / 2 = x
        return math.inf

    @property
    def rest(self):
        """(time, position) at which the train comes to rest for good, or None if it never does."""
        if self.v[-1] == 0 and self.a[-1] == 0:
            return float(self.t[-1]), float(self.s[-1])
        return None

    @property
    def constant_speed(self) -> bool:
        return self.t.size == 1 and self.a[0] == 0

    def speed_range(self, t_end: float) -> tuple[float, float]:
        """(lowest, highest) speed (m/s) over 0 <= t <= t_end (linear in each segment: its ends)."""
        t = np.concatenate([[0.0, float(t_end)], self.t[(self.t > 0) & (self.t < t_end)]])
        v = np.concatenate([self.speed(t), self.v[(self.t > 0) & (self.t < t_end)]])
        return float(max(v.min(), 0.0)), float(v.max())

    def table(self) -> np.ndarray:
        """The segments as one contiguous (4, n) array [t; s; v; a] for the compiled kernels."""
        return np.ascontiguousarray(np.vstack([self.t, self.s, self.v, self.a]))

    def describe(self, t_end: float) -> dict:
        """The summary's ``motion`` block: the speed range (km/h) over the run, the law, where it rests."""
        lo, hi = self.speed_range(t_end)
        out = {"speed_min_kmh": lo * 3.6, "speed_max_kmh": hi * 3.6, "law": self.kind,
               "acceleration": float(self.a[0]) if self.kind != "tabulated" else None,
               "distance": float(self.position(t_end))}
        if self.rest is not None and self.rest[0] <= t_end:
            out["rest_time"], out["rest_position"] = self.rest
        return out

    def __eq__(self, other):
        return isinstance(other, Motion) and all(np.array_equal(x, y) for x, y in zip(
            (self.t, self.s, self.v, self.a), (other.t, other.s, other.v, other.a)))

    def __hash__(self):
        return hash(self.table().tobytes())

    def __repr__(self):
        return f"Motion(t={self.t.tolist()}, s={self.s.tolist()}, v={self.v.tolist()}, a={self.a.tolist()})"
