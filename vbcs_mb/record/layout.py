"""Which channel goes where, and everything else a recording is arranged by (no rerun needed, picklable).

Channels are grouped into time-series entities (:func:`series_layout`, paths in
docs/recordings.md); each series gets its car's colour (shades of it for a car's bogies and
wheels), spans a sequential palette of their own, actuator traces target / command / measured.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..analysis import static_loads, static_midspan_deflection
from .channels import QUANTITY, actuator_names
from .scales import default_exaggeration, default_force_scale
from .sideview import SideView
from .style import COMMAND, GEOMETRY_RATE, MEASURED, TARGET, car_color, shades, span_colors


@dataclass(frozen=True)
class Series:
    """Channels logged together as one Scalars entity (one row per step, one value per channel).

    ``cols`` index the row; if ``minus`` is given the values are ``row[cols] - row[minus]``; they are logged
    times ``scale``, in ``unit``.
    """

    entity: str
    cols: tuple
    names: tuple
    unit: str
    minus: tuple = ()
    colors: tuple = ()
    widths: tuple = ()
    scale: float = 1.0  # plotted = scale x SI value (1e3: m -> mm)


def actuator_channels(channel_names, actuators=None) -> list:
    """Per actuator: its name, control ("disp" or "force", from ``actuators`` if given, else "disp") and
    the channel names (or None) of its target, command, measured value of the controlled quantity
    (``meas`` for displacement control, ``force`` for force control), ``meas`` and ``force``."""
    have = set(channel_names)
    control = {a.name: a.control for a in actuators or ()}
    out = []
    for a in actuator_names(channel_names):
        ch = {q: (f"{a}.{q}" if f"{a}.{q}" in have else None) for q in ("target", "cmd", "meas", "force")}
        c = control.get(a, "disp")
        out.append({"name": a, "control": c, **ch, "measured": ch["force"] if c == "force" else ch["meas"]})
    return out


def series_layout(setup, channel_names, actuators=None) -> list:
    """Group the channels into time-series entities (see docs/recordings.md)."""
    idx = {n: i for i, n in enumerate(channel_names)}
    used, out = set(), []

    def add(entity, names, labels, quantity, minus=(), colors=(), widths=()):
        used.update(names)
        used.update(minus)
        unit, scale = QUANTITY.get(quantity, (quantity, 1.0))
        out.append(Series(entity, tuple(idx[n] for n in names), tuple(labels), unit, tuple(idx[n] for n in minus),
                          tuple(colors), tuple(widths), scale))

    spans = range(1, setup.bridge.spans + 1)
    for q in ("disp", "vel", "acc"):
        names = [f"span{j}.mid.{q}" for j in spans if f"span{j}.mid.{q}" in idx]
        if names:
            colors = span_colors(setup.bridge.spans)[:len(names)]
            if q == "acc":  # the raw signal thin and light, under its 30 Hz low-pass (ACC30)
                colors = [shades(c, 3)[2] for c in colors]
            add(f"timeseries/midspan/{q}", names, [n.split(".")[0] + (" raw" if q == "acc" else "") for n in names],
                q, colors=colors, widths=[1.0] * len(names) if q == "acc" else ())
    v = setup.vehicle
    for k in sorted({b.car for b in v.bodies} | {c.car for c in v.contacts}):
        groups = {}
        for b in v.bodies:
            if b.car == k:
                groups.setdefault("body" if b.role == "body" else f"{b.role}s", []).append(b.name)
        for group, bodies in groups.items():
            for q in ("disp", "pitch"):
                names = [f"{b}.{q}" for b in bodies if f"{b}.{q}" in idx]
                if names:
                    add(f"timeseries/car{k}/{group}/{q}", names, [n.rsplit(".", 1)[0] for n in names], q,
                        colors=shades(car_color(k), len(names)))
        if f"car{k}.x" in idx:
            add(f"timeseries/car{k}/x", [f"car{k}.x"], [f"car{k}.x"], "x", colors=[car_color(k)])
        for q in ("disp", "force"):
            names = [f"{c.name}.{q}" for c in v.contacts if c.car == k and f"{c.name}.{q}" in idx]
            if names:
                add(f"timeseries/car{k}/contacts/{q}", names, [n.split(".")[0] for n in names], q,
                    colors=shades(car_color(k), len(names)))
    style = {"target": (TARGET, 3.5), "command": (COMMAND, 1.5), "measured": (MEASURED, 1.5)}
    for a in actuator_channels(channel_names, actuators):
        unit = "force" if a["control"] == "force" else "disp"
        ref = a["target"] or a["cmd"]
        present = [(n, label) for n, label in ((a["target"], "target"), (a["cmd"], "command"),
                                               (a["measured"], "measured")) if n]
        if a["measured"] and ref:
            add(f"timeseries/actuators/{a['name']}/tracking", [n for n, _ in present], [lb for _, lb in present],
                unit, colors=[style[lb][0] for _, lb in present], widths=[style[lb][1] for _, lb in present])
            add(f"timeseries/actuators/{a['name']}/error", [a["measured"]],
                [f"measured - {'target' if a['target'] else 'command'}"], unit, minus=[ref], colors=[MEASURED])
        other = a["force"] if a["control"] == "disp" else a["meas"]
        if other:
            add(f"timeseries/actuators/{a['name']}/{'force' if a['control'] == 'disp' else 'disp'}", [other],
                ["measured"], "force" if a["control"] == "disp" else "disp", colors=[MEASURED])
    for n in channel_names:
        if n not in used:
            add("timeseries/other/" + n.replace(".", "/"), [n], [n], "")
    return out


class Layout:
    """Everything a recording is arranged by, computed from the setup without rerun (picklable).

    Shared by the writer (here or in a child process) and the :class:`~vbcs_mb.record.Recorder` front end.
    """

    def __init__(self, setup, channel_names, geometry_rate=GEOMETRY_RATE, exaggeration=None, specimen_car=None,
                 actuators=None, name=None, force_scale=None):
        if not geometry_rate > 0:
            raise ValueError(f"geometry_rate must be > 0 Hz, got {geometry_rate}")
        self.channel_names = list(channel_names)
        self.geometry_rate = float(geometry_rate)
        loads = static_loads(setup)
        self.static_deflection = static_midspan_deflection(setup, loads)
        self.exaggeration = float(exaggeration) if exaggeration else default_exaggeration(setup,
                                                                                         self.static_deflection)
        self.force_scale = float(force_scale) if force_scale else default_force_scale(setup, loads)
        self.every = max(1, int(round(1.0 / (self.geometry_rate * setup.dt))))  # steps per side-view frame
        self.specimen_car = specimen_car
        self.name = name or Path(str(setup.source)).stem
        self.series = series_layout(setup, self.channel_names, actuators)
        self.view = SideView(setup, self.channel_names, self.exaggeration, self.force_scale, specimen_car, actuators,
                             self.static_deflection)
        self.deck_exaggeration = self.view.Ed
        self.setup = self.view.setup
        self.acc = next((s for s in self.series if s.entity == "timeseries/midspan/acc"), None)
        idx = {n: i for i, n in enumerate(self.channel_names)}
        self.monitors = []  # (actuator, reference column, measured column, scale to the plotted unit, unit)
        for a in actuator_channels(self.channel_names, actuators):
            ref = a["target"] or a["cmd"]
            if ref and a["measured"]:
                scale, unit = (1e-3, "kN") if a["control"] == "force" else (1e3, "mm")
                self.monitors.append((a["name"], idx[ref], idx[a["measured"]], scale, unit))

    def readme(self) -> str:
        s, b, v, w = self.setup, self.setup.bridge, self.setup.vehicle, self.view
        lines = [
            f"# {self.name}",
            f"`{s.source}`: {v.name}, {v.n_cars} car(s), {len(v.contacts)} contacts, {s.speed * 3.6:g} km/h over "
            f"{b.spans} x {b.span_length:g} m; dt {s.dt * 1e3:g} ms.",
            "",
            f"- Deck deflection drawn **x{self.deck_exaggeration:g}**, the vehicle's and the track's displacements "
            f"relative to the deck (roughness, bounce, pitch, strokes) **x{self.exaggeration:g}**" + (
                f"; the side view also stretches heights x{w.stretch:g}, the close-up (car {w.focus}) does not."
                if w.stretch > 1 else f" (heights true); the close-up follows car {w.focus}."),
            f"- Force arrows: one per bogie (the sum of its wheels' forces; a wheel without one: its own), "
            f"1 m = {self.force_scale / 1e3:g} kN, pressing down, tip at the wheels.",
            "- One colour per car in every view (shades: its bogies and wheels, front dark).",
            f"- Frames every {self.every * s.dt * 1e3:g} ms; series every step on `sim_time`.",
        ]
        if self.specimen_car is not None:
            lines += [f"- Hybrid test: **car {self.specimen_car}** is in the lab; actuators red. Tracking: target "
                      "(wide grey), command (orange), measured (red)."]
        lines += ["", "Entity paths: docs/recordings.md."]
        return "\n".join(lines)
