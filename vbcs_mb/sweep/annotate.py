"""What a speed plot tells besides its curves: the title (scenario, engine, ``--set``), the bridge's data, the
EN 1990 A2 limits kept in view, the resonance speeds of a train and where wheels lost contact.

* Resonance: a train of equal coaches of length D excites a span of first frequency f0 at
  v_k = f0 D / k (k = 1, 2, 3, ...): one coach passes per k periods. E.g. HSLM-A1 (D = 18 m) on
  scenarios/hslm_a1.toml (f0 = 4.06 Hz): v_1 = 4.06 x 18 x 3.6 = 263 km/h, v_2 = 132 km/h.
* The deck-acceleration axis stops at :data:`CLIP` x the 5 m/s^2 limit, so the limits stay readable;
  a curve that goes above it is clipped and its maximum written at the top.
* Contact loss: rows with ``separations > 0`` (the count of wheel separations of a run; a column only
  sweeps of vehicles with contact lift-off have) are marked at the speeds where they happen.

>>> round(resonance_speeds(4.06, 18.0, (100, 300))[0][1], 1)
263.1
"""

from __future__ import annotations

from pathlib import Path

CLIP = 3.0  # the deck-acceleration axis ends at 3 x 5 m/s^2 (15 m/s^2) when a curve goes higher
DESIGN = 1.2  # EN 1991-2 6.4.6.2: speeds up to 1.2 x the line's maximum


def title(name, engine, overrides=()) -> str:
    """'hslm_a1 (handcoded; --set bridge.damping_ratio=0.02)'."""
    sets = "; " + " ".join(f"--set {o}" for o in overrides) if overrides else ""
    return f"{name} ({engine}{sets})"


def bridge_line(bridge) -> str:
    """'1 x 20 m span, f0 = 4.06 Hz, damping 1 %' from a BridgeSpec."""
    spans = f"{bridge.spans} x {bridge.span_length:g} m span" + ("s" if bridge.spans > 1 else "")
    kind = ", continuous" if getattr(bridge, "continuous", False) and bridge.spans > 1 else ""
    return f"{spans}{kind}, f0 = {bridge.frequency(1):.3g} Hz, damping {100 * bridge.damping_ratio:.3g} %"


def bridge_of(scenario, overrides=()):
    """The BridgeSpec of a scenario file with ``--set`` overrides, or None if it cannot be read."""
    from ..errors import VbcsError
    from ..scenario.loader import load

    try:
        return load(Path(scenario), list(overrides)).to_setup().bridge
    except (VbcsError, OSError, ValueError):
        return None


def resonance_speeds(f0, D, speed_range, kmax=4) -> list:
    """[(k, v_k in km/h)] of v_k = f0 D / k inside ``speed_range`` (km/h)."""
    lo, hi = speed_range
    return [(k, 3.6 * f0 * D / k) for k in range(1, kmax + 1) if lo <= 3.6 * f0 * D / k <= hi]


def coach_length(train):
    """D (m) of an HSLM-A train name ('A1'..'A10'), else None."""
    from ..vehicle.hslm import TRAINS

    t = TRAINS.get(str(train))
    return t[1] if t else None


def mark_resonances(ax, f0, trains, colors, speed_range) -> None:
    """Small triangles at the top of ``ax`` at v = f0 D / k for each train (its colour), one legend entry."""
    first = True
    for train, c in zip(trains, colors):
        D = coach_length(train)
        if D is None:
            continue
        for k, v in resonance_speeds(f0, D, speed_range):
            ax.plot([v], [1.0], marker="v", ms=6, color=c, transform=ax.get_xaxis_transform(), clip_on=False,
                    ls="none", label="resonance v = f0 D / k (k = 1, 2, ...)" if first else None)
            first = False


def mark_design_speed(ax, design_kmh) -> None:
    """The 1.2 x design-speed line (EN 1991-2 6.4.6.2) of a line's maximum speed ``design_kmh``."""
    if design_kmh:
        ax.axvline(DESIGN * design_kmh, color="0.3", ls=":", lw=1.2,
                   label=f"1.2 x design speed ({DESIGN:g} x {design_kmh:g} = {DESIGN * design_kmh:g} km/h)")


def clip_acceleration(ax, top_value, where=None) -> None:
    """Keep the 3.5 / 5 m/s^2 limits readable: the axis ends at CLIP x 5 m/s^2 if the data go higher
    (their maximum ``top_value`` is then written at the top, at speed ``where``)."""
    cap = CLIP * 5.0
    if top_value > cap:
        ax.set_ylim(0, cap)
        ax.annotate(f"clipped at {cap:g} m/s²; max {top_value:.3g} m/s²" + (f" at {where:g} km/h" if where else ""),
                    (0.99, 0.97), xycoords="axes fraction", ha="right", va="top", fontsize=8, color="0.25",
                    bbox={"boxstyle": "round", "fc": "white", "ec": "0.7", "alpha": 0.9})
    else:
        ax.set_ylim(0, max(top_value, 5.0) * 1.1)


def separation_speeds(rows, speed_key="run.speed_kmh") -> list:
    """Speeds (km/h, sorted) of the rows whose ``separations`` column is > 0 (none without the column)."""
    out = set()
    for r in rows:
        s = r.get("separations", "")
        try:
            if s not in ("", None) and float(s) > 0:
                out.add(float(r[speed_key]))
        except (TypeError, ValueError):
            continue
    return sorted(out)


def mark_separations(ax, speeds) -> None:
    """Red crosses along the bottom of ``ax`` where wheels lost contact."""
    if speeds:
        ax.plot(speeds, [0.0] * len(speeds), "x", color="C3", ms=7, mew=2, transform=ax.get_xaxis_transform(),
                clip_on=False, label=f"wheel separations (contact loss) at {len(speeds)} speed(s)")
