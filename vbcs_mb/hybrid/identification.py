"""``vbcs identify``: the plant of a scenario's site, alone (the test's own limits, gate and audit log).

A test identifies its plant itself before the first command (:func:`~.prepare.prepare`,
``hybrid.plant_file = "auto"``); :func:`identify_scenario` does that step on its own and writes
``plant.json``, which a later test reads (``hybrid.plant_file = "<path>"``).
"""

from __future__ import annotations

from pathlib import Path

from .config import HybridConfig
from .experiment import experimental_setup, limits, link_options, virtual_lab
from .gate import AuditLog
from .link.remote import open_site

__all__ = ["identify_scenario"]


def identify_scenario(scenario, site_url=None, out=None, key_file=None, realtime=False, log=None):
    """``vbcs identify``: the plant of the scenario's site (the test's own limits, gate and audit log)."""
    from .ident.session import IdentifyOptions, identify

    setup = scenario.to_setup()
    cfg = HybridConfig.from_scenario(scenario, None, site_url)
    xs = experimental_setup(setup, cfg, scenario.path)
    options = link_options(scenario, cfg, realtime, key_file)
    site = open_site(cfg.site, xs.actuators, setup.dt, lambda: virtual_lab(setup, cfg, xs), **options)
    audit = None
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
        audit = AuditLog(Path(out) / "commands.csv", xs.actuators)
    try:
        plant = identify(site, limits(cfg), setup.dt, IdentifyOptions.from_hybrid(cfg), cfg.ramp_time, audit,
                         realtime, log)
    finally:
        if audit is not None:
            audit.close()
    plant.site, plant.scenario = cfg.site, str(scenario.path)
    if out is not None:
        plant.save(Path(out) / "plant.json")
    return plant
