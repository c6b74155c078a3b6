"""The wheels in a run's summary: contact forces, unloading, loss of contact, and the warnings.

Per contact (``summary["wheels"][name]``), from its force channel and the engine's flight log
(:func:`vbcs_mb.engines.contact.flight_log`):

- ``min_force`` (N): the smallest contact force (pressing down, static load included);
- ``unloading_ratio``: dQ / Q0 = (Q0 - min_force) / Q0, Q0 the static load: 0 while the force
  never drops below its static value, 1 when the wheel is fully unloaded (it leaves the rail),
  above 1 when a tied wheel (``linear``) pulls the rail; None for a contact without static load;
- for a contact that can leave the rail (its springs carry its load): ``separations`` (count),
  ``airborne_time`` (s, all flights), ``longest_flight`` (s), ``flights`` ([t_off, t_on, x_off,
  x_on]: times in s and track positions in m of the separation and the landing, interpolated
  within the step; t_on None while still airborne at the end).

Over the wheels (top level): ``separations`` (total), ``airborne_time`` and ``longest_flight``
(the largest of any wheel), ``unloading_ratio_max`` and ``contact_law``. Under ``linear`` the
separations count where the tied wheel pulled the rail (a real one would have lifted off), and
a force below zero adds a line to ``summary["warnings"]``: the result is not physical.

>>> s = {}
>>> add_warning(s, "first"); add_warning(s, "second"); s
{'warnings': ['first', 'second']}
"""

from __future__ import annotations

import numpy as np

TENSION = 1.0  # N: a force below -TENSION is a pulling wheel (round-off of a force of 1e5 N is far below)


def add_warning(summary: dict, line: str) -> None:
    """Append a one-line, human-readable warning to ``summary["warnings"]`` (created if absent)."""
    summary.setdefault("warnings", []).append(" ".join(str(line).split()))


def wheel_fields(setup, data: dict, static, flights=None) -> dict:
    """The summary fields of the module docstring; ``static``: the contacts' static loads (N)."""
    t = data["t"]
    names = [c.name for c in setup.vehicle.contacts]
    flights = flights or {}
    wheels, warnings = {}, []
    for name, q0 in zip(names, static):
        f = data[f"{name}.force"]
        i = int(np.argmin(f))
        w = {"min_force": float(f[i]), "unloading_ratio": float((q0 - f[i]) / q0) if q0 > 0 else None}
        if name in flights:
            w.update(flights[name])
        wheels[name] = w
    law = getattr(setup, "contact_law", "linear")
    pulled = [(n, w) for n, w in wheels.items() if w["min_force"] < -TENSION]
    if pulled and law == "linear":
        name, w = min(pulled, key=lambda p: p[1]["min_force"])
        k = int(np.argmin(data[f"{name}.force"]))
        ratio = f" ({w['unloading_ratio'] - 1:.0%} of its static load)" if w["unloading_ratio"] is not None else ""
        warnings.append(f"contact.law = \"linear\": {len(pulled)} wheel(s) pulled the rail, {name} with "
                        f"{-w['min_force'] / 1e3:.3g} kN{ratio} at t = {t[k]:.3f} s: a real wheel lifts off there, "
                        "so this result is not physical; run with contact.law = \"unilateral\"")
    lifted = [w for w in wheels.values() if "separations" in w]
    ratios = [w["unloading_ratio"] for w in wheels.values() if w["unloading_ratio"] is not None]
    out = {
        "contact_law": law,
        "separations": int(sum(w["separations"] for w in lifted)),
        "airborne_time": max((w["airborne_time"] for w in lifted), default=0.0),
        "longest_flight": max((w["longest_flight"] for w in lifted), default=0.0),
        "unloading_ratio_max": max(ratios) if ratios else None,
        "wheels": wheels,
    }
    return out, warnings


def lift_off_line(summary: dict) -> str:
    """The run line's words on the wheels: which left the rail and for how long, or that a tied one
    pulled it; "" when every wheel stayed on."""
    n = summary.get("separations") or 0
    wheels = summary.get("wheels") or {}
    if summary.get("contact_law") == "linear":
        pulled = [w for w in wheels.values() if w["min_force"] < -TENSION]
        if pulled:
            return (f"; TENSION: {len(pulled)} wheel(s) pulled the rail (min contact force "
                    f"{min(w['min_force'] for w in pulled) / 1e3:.3g} kN), not physical under the linear contact")
        return ""
    if not n:
        return ""
    off = [(k, w) for k, w in wheels.items() if w.get("separations")]
    first = min(((w["flights"][0][0], k, w["flights"][0][2]) for k, w in off if w.get("flights")), default=None)
    where = f", first {first[1]} at t = {first[0]:.3f} s, x = {first[2]:.2f} m" if first else ""
    return (f"; CONTACT LOST: {len(off)} wheel(s) left the rail {n} time(s), airborne up to "
            f"{summary['airborne_time'] * 1e3:.1f} ms, the longest flight {summary['longest_flight'] * 1e3:.1f} ms"
            + where)
