"""The interface both engines share, and the channel names of the output contract.

An engine is built from a :class:`~vbcs_mb.setup.Setup` and advanced one step at a
time, so a driver (the plain run loop, the hybrid loop) can read the coupling
displacements and inject forces between steps::

    engine = HandcodedEngine(setup)
    for k in range(setup.n_steps):
        engine.step()
        row = engine.sample()          # values of engine.channel_names at engine.t

The interface is :class:`Engine`; engines are registered in :mod:`vbcs_mb.engines`.
Hybrid hooks: ``contact_state()`` returns (w, w_dot, x) of every contact, i.e. the
track point's vertical position (bridge deflection plus roughness, m, up) and its
rate along the moving contact, and the contact's track position (m);
``predict_contacts()`` returns (w, w_dot) at the end of the next step, before its
forces are known; ``set_contact_forces(f)`` adds forces (N, pressing down, one per
contact) applied at the contacts from the next step on (proxy points of a removed
carriage); ``car_state()`` returns each carriage's longitudinal deviation from the
prescribed motion (m) and its rate, and ``set_car_forces(f)`` adds longitudinal
forces (N, forward) on the carriages (the coupler reactions of a removed carriage).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..bridge.stations import channels as station_channels
from ..setup import Setup


class Engine(Protocol):
    """What every registered engine provides (tests/engine_contract.py checks it on each).

    Built as ``cls(setup, **options)`` (options: the engine's scenario section); advanced
    one step at a time with ``step()`` (t += dt); ``sample()`` gives the values of
    ``channel_names`` at ``t``. A non-physical state raises
    :class:`~vbcs_mb.errors.DivergedError` (one line: time, channel, likely cause).
    """

    name: str
    setup: Setup
    t: float
    channel_names: list

    def step(self) -> None: ...

    def sample(self) -> np.ndarray: ...

    # Optional: def advance(self, n: int, out: np.ndarray) -> None
    #     Take n steps at once, writing [t, sample()] after step i into out[i] ((n, 1 + len(channel_names)),
    #     the run's rows); exactly n times step() + sample(), bit for bit. A failing step raises as
    #     step() does, the error's ``steps`` = the rows of out that are good. The run loop uses it when
    #     nothing runs between steps (no driver, no on_step hook, not paced).

    def contact_state(self) -> tuple:
        """(w, w_dot, x) per contact: track height (bridge + roughness, m), its rate, position (m)."""

    def contact_forces(self) -> np.ndarray:
        """Contact forces now (N, pressing down, weight and injected forces included)."""

    def predict_contacts(self) -> tuple:
        """(w, w_dot) per contact at the end of the next step, before its forces are known."""

    def set_contact_forces(self, f: np.ndarray) -> None:
        """Extra forces (N, pressing down) per contact from the next step on (proxy points)."""

    def car_state(self) -> tuple:
        """(deviation m, rate m/s) of each carriage from the prescribed longitudinal motion."""

    def set_car_forces(self, f: np.ndarray) -> None:
        """Longitudinal forces (N, forward) on the carriages from the next step on."""

    def deck_deflection(self, x: np.ndarray) -> np.ndarray:
        """Bridge deflection (m, up) at track positions x now; 0 off the spans."""

    def describe(self) -> dict:
        """{"engine": name, "integrator": ..., engine-specific facts} (summaries, the bench)."""

    def diagnose(self) -> str:
        """The likely cause of a failed or diverged step, in a few words."""

    def close(self) -> None: ...


def channel_names(setup: Setup) -> list:
    """Output channels, in file order.

    ``span{j}.mid.disp|vel|acc`` (m, m/s, m/s^2; j from 1, first span entered);
    per body ``{body}.disp`` (m) and, if it pitches, ``{body}.pitch`` (rad), where
    train bodies are named ``car{k}.body`` and ``car{k}.bogie{b}``; ``car{k}.x`` (m,
    track position of the carriage's centre); per contact ``contact{c}.disp`` (m,
    bridge plus roughness under it) and ``contact{c}.force`` (N, pressing down, static
    weight included). The stations of ``output.stations`` (:mod:`vbcs_mb.bridge.stations`) add
    their channels after the midspans'.
    """
    v = setup.vehicle
    names = [f"span{j}.mid.{q}" for j in range(1, setup.bridge.spans + 1) for q in ("disp", "vel", "acc")]
    names += station_channels(setup.stations, setup.bridge)
    for b in v.bodies:
        names.append(f"{b.name}.disp")
        if b.pitches:
            names.append(f"{b.name}.pitch")
    names += [f"car{k}.x" for k in range(1, v.n_cars + 1) if any(b.car == k for b in v.bodies)]
    for c in v.contacts:
        names += [f"{c.name}.disp", f"{c.name}.force"]
    return names
