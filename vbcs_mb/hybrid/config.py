"""A hybrid test's settings as typed, frozen objects, made once from the scenario.

:class:`HybridConfig` is the scenario's ``[hybrid]`` section (every key, validated by the
loader against ``vbcs_mb/scenario/schema.py``: units, defaults and rules are there and in
docs/scenario-keys.md), with the command line's choices (``--compensation``, ``--site``)
applied; the assembly of a test reads it, and passes it to the controller, the virtual lab and
the remote site, instead of the section's dict. :class:`LabConfig` is ``vbcs lab``'s
``[lab]`` section, its "auto" limits resolved to the ``[hybrid]`` interlocks of the same name.

>>> from vbcs_mb.scenario.loader import load_text
>>> sc = load_text('[vehicle]\\nmodel = "sdof"\\n[hybrid]\\nstroke_limit = 0.05\\n', "demo.toml")
>>> cfg = HybridConfig.from_scenario(sc, compensation="inverse")
>>> cfg.compensation, cfg.stroke_limit, cfg.eq15
('inverse', 0.05, (1.5, 210.0, 0.0005))
>>> LabConfig.from_scenario(sc).stroke_limit      # [lab] stroke_limit = "auto": the interlock's
0.05
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace


@dataclass(frozen=True)
class HybridConfig:
    """The ``[hybrid]`` keys, SI units (what each means: ``vbcs keys``, docs/scenario-keys.md)."""

    # the experimental setup
    specimen_car: int  # 0: the middle carriage
    contacts_per_actuator: int
    horizontal: bool
    site: str  # "local" or "udp://HOST:PORT"
    # the controller
    compensation: str  # none | polynomial | inverse | adaptive
    compensation_design: str  # plant | eq15
    plant_file: str  # "auto" | a path | ""
    loop_check: str  # perturb | nominal | off
    loop_limit: float  # -
    identify_period: float  # s
    identify_band_hz: float  # Hz
    identify_amplitude: float  # m
    identify_periods: int  # -
    identify_max_order: int  # -
    compensation_order: int
    compensation_band_hz: float  # Hz, 0: unbounded
    compensation_delay: float | str  # s, or "auto"
    filter_hz: float  # Hz, 0: no filter
    pid_kp: float  # -
    pid_ki: float  # 1/s
    pid_kd: float  # s
    # the virtual lab's actuator: paper Eq. 15 (also the model the compensators invert)
    actuator: str  # eq15 | servo_hydraulic | vrths
    lab_rest: str  # track | level: where the virtual lab's specimen rests before the test
    actuator_xi: float  # -
    actuator_w: float  # rad/s
    actuator_tau: float  # s
    # the servo-hydraulic actuator (actuator = "servo_hydraulic")
    servo_valve_time: float  # s
    servo_valve_flow: float  # m^3/s
    servo_kp: float  # 1/m
    servo_ki: float  # 1/(m s)
    servo_kd: float  # s/m
    servo_area: float  # m^2
    servo_bulk_modulus: float  # Pa
    servo_volume: float  # m^3
    servo_leakage: float  # m^3/(s Pa)
    servo_piston_mass: float  # kg
    servo_damping: float  # N s/m
    servo_delay: float  # s
    # the RTHS benchmark's plant (actuator = "vrths")
    vrths_a1_beta0: float  # N/(m s^3)
    vrths_beta1: float  # 1/s
    vrths_beta2: float  # 1/s^2
    vrths_a2: float  # N/m
    vrths_a3: float  # 1/s
    vrths_gain: float  # -
    vrths_rate: float  # Hz
    vrths_adc_bits: int  # -
    vrths_adc_span: float  # V
    vrths_m_per_volt: float  # m/V
    vrths_n_per_volt: float  # N/V
    vrths_noise: float  # V rms
    vrths_capacity: float  # N
    vrths_piston_mass: float  # kg
    vrths_seed: int  # -
    vrths_noise_source: str  # independent | benchmark
    # the interlocks (the command gate) and the safe stop
    stroke_limit: float  # m
    velocity_limit: float  # m/s
    acceleration_limit: float  # m/s^2
    force_limit: float  # N
    tracking_limit: float  # m
    ramp_time: float  # s
    start_ramp_time: float  # s, the start ramp (from the lab's rest to the test's start)
    # a remote site
    max_hold: int  # steps
    step_timeout: float  # s
    link_timeout: float  # s
    key_file: str  # "" = none

    @classmethod
    def from_section(cls, values: dict) -> HybridConfig:
        """From a validated ``[hybrid]`` section: every key, no other (a key missing here or in the
        schema is a TypeError naming it, so the two cannot drift apart)."""
        return cls(**values)

    @classmethod
    def from_scenario(cls, scenario, compensation=None, site=None) -> HybridConfig:
        """The scenario's ``[hybrid]`` section; ``compensation`` and ``site``, when given, replace its own."""
        cfg = cls.from_section(scenario.section("hybrid"))
        given = {k: v for k, v in (("compensation", compensation), ("site", site)) if v}
        return replace(cfg, **given) if given else cfg

    @property
    def eq15(self) -> tuple:
        """(xi, w rad/s, tau s) of paper Eq. 15."""
        return self.actuator_xi, self.actuator_w, self.actuator_tau

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class LabConfig:
    """``vbcs lab``'s own envelope and timing (``[lab]``), every limit resolved to a number."""

    stroke_limit: float  # m
    velocity_limit: float  # m/s
    acceleration_limit: float  # m/s^2
    force_limit: float  # N
    hold_timeout: float  # s, the watchdog
    ramp_time: float  # s, the ramp to rest when a session ends (at least)

    @classmethod
    def from_scenario(cls, scenario) -> LabConfig:
        """``[lab]``; a limit "auto" takes the ``[hybrid]`` interlock of the same name."""
        lab, h = scenario.section("lab"), scenario.section("hybrid")

        def pick(name):
            return h.get(name, math.inf) if lab[name] == "auto" else lab[name]

        return cls(**{f.name: pick(f.name) if f.name.endswith("_limit") else lab[f.name] for f in fields(cls)})
