"""Identification on a site: excite, ramp to safe, fit, and the plant the test will use.

:func:`identify` runs on any :class:`~vbcs_mb.hybrid.site.Site` (the virtual lab, or a remote lab
over the authenticated link: the excitation crosses it as test commands do), in a session of
its own (connected here, closed at the end: the test then starts from rest): the experiment
of :mod:`.excite` through a :class:`~vbcs_mb.hybrid.gate.CommandGate` with the test's limits
(and ``audit``, the log of every command, phase "identify" then "ramp"), the safe ramp to the
start, then the fit of :mod:`.fit`. A trip or a lost link is an error naming it, after the ramp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import VbcsError
from ..gate import CommandGate, ramp_to_safe
from .excite import Excitation, run_excitation
from .fit import frf, response, select_order
from .plant import IdentifiedPlant

__all__ = ["IdentifyOptions", "identify", "fit_record"]


@dataclass(frozen=True)
class IdentifyOptions:
    """The experiment (``[hybrid]`` keys ``identify_*``): multisine period (s), highest line (Hz),
    largest excursion from the start (m), measured periods per block, the largest model order,
    and the fraction of the velocity and acceleration limits it may use."""

    period: float = 1.0
    band_hz: float = 100.0
    amplitude: float = 1e-3
    periods: int = 2
    max_order: int = 40
    fraction: float = 0.25

    @classmethod
    def from_hybrid(cls, cfg) -> "IdentifyOptions":
        return cls(cfg.identify_period, cfg.identify_band_hz, cfg.identify_amplitude, cfg.identify_periods,
                   cfg.identify_max_order)


def fit_record(ex, rec, excited, names, dt, max_order=40, noise_std=None) -> IdentifiedPlant:
    """The plant fitted to a completed experiment's record (``excited``: the input mask)."""
    u = rec.command[:, excited] - rec.start_disp[excited]
    y = np.hstack([rec.disp[:, excited] - rec.start_disp[excited], rec.force[:, excited] - rec.start_force[excited]])
    if noise_std is not None:  # a test's sensor noise on the measurements
        y = y + noise_std(y.shape)
    f, G, noise, x = frf(ex, y, u)
    scale = np.sqrt(np.mean(np.abs(G) ** 2, axis=(0, 2)))
    fit = select_order(f, G, dt, max_order, noise=noise, scale=np.where(scale > 0, scale, 1.0), x=x)
    n = int(excited.sum())
    E, M = fit.fitted - G, response(fit.A, fit.B, fit.C, fit.D, f, dt) - G
    part = lambda X, s: float(np.sqrt(np.sum(np.abs(X[:, s]) ** 2) / np.sum(np.abs(G[:, s]) ** 2)))  # noqa: E731
    disp, force = slice(0, n), slice(n, 2 * n)
    quality = {"nrmse": fit.nrmse, "nrmse_disp": part(E, disp), "nrmse_force": part(E, force),
               "frf_nrmse_disp": part(M, disp), "frf_nrmse_force": part(M, force), "order": fit.order,
               "scores": [list(s) for s in fit.scores]}
    return IdentifiedPlant(dt, tuple(names), fit.A, fit.B, fit.C, fit.D, fit.modes, quality, {"f_hz": f, "G": G},
                           ex.summary())


def identify(site, limits, dt, options: IdentifyOptions = IdentifyOptions(), ramp_time=0.5, audit=None,
             realtime=False, log=None, noise_std=None) -> IdentifiedPlant:
    """Identify the loaded plant behind ``site`` (module doc); returns the fitted model."""
    acts = site.actuators
    excited = np.array([a.control == "disp" for a in acts])
    if not excited.any():
        raise VbcsError("identification: the site has no displacement-controlled actuator to excite")
    ex = Excitation.design(dt, int(excited.sum()), options.period, options.band_hz, amplitude=options.amplitude,
                           velocity=limits.velocity, acceleration=limits.acceleration, fraction=options.fraction,
                           periods=options.periods)
    if log:
        s = ex.summary()
        log(f"identification: {s['lines']} lines {s['f_min_hz']:g}-{s['f_max_hz']:g} Hz, {s['blocks']} block(s), "
            f"{s['duration_s']:.1f} s, peak {s['peak_m'] * 1e3:.3g} mm, {s['peak_rate_m_s']:.3g} m/s, "
            f"{s['peak_acceleration_m_s2']:.3g} m/s^2")
    gate = CommandGate(acts, limits, dt, audit)
    site.connect()
    try:
        if hasattr(site, "arm"):  # as a test's site: ready to answer the first command in time
            site.arm()
        rec = run_excitation(site, gate, ex, excited, realtime)
        ramp = ramp_to_safe(site, gate, gate.start, ramp_time, realtime=realtime)
    finally:
        site.close()
    if not rec.completed:
        raise VbcsError(f"identification stopped: {rec.reason}; safe ramp "
                        f"{'completed' if ramp['completed'] else 'not completed: ' + str(ramp['reason'])}")
    plant = fit_record(ex, rec, excited, [a.name for a, e in zip(acts, excited) if e], dt, options.max_order,
                       noise_std)
    plant.excitation["commands_sent"] = gate.sent
    plant.excitation["safe_ramp"] = {k: ramp[k] for k in ("steps", "completed", "reason")}
    return plant
