"""The canonical table of scenario keys: default, unit, meaning, type and rule.

The ``[vehicle]`` section holds ``model`` plus the chosen model's own parameters
(each model script declares them, see :mod:`vbcs_mb.vehicle.presets`); each engine's
own settings are the section named after it (``[handcoded]``, ``[exudyn]``), declared
in the engine registry (:mod:`vbcs_mb.engines`). ``docs()``
renders this table as the scenario reference in the README.
"""

from __future__ import annotations

from ..hybrid.names import COMPENSATIONS
from ..params import Param

SECTIONS = {
    "bridge": {
        "spans": Param(1, "-", "number of spans", "int", "positive"),
        "span_length": Param(25.0, "m", "length of each span", "float", "positive"),
        "mass_per_length": Param(2303.0, "kg/m", "mass per unit length", "float", "positive"),
        "EI": Param(8.323e9, "N m^2", "bending stiffness", "float", "positive"),
        "damping_ratio": Param(0.0, "-", "Rayleigh damping ratio, matched at a span's first two modes", "float",
                               "fraction"),
        "elements_per_span": Param(50, "-", "Euler-Bernoulli (hand-coded) / ANCF (Exudyn) elements per span",
                                   "int", "positive"),
        "gap": Param(0.01, "m", "gap between consecutive separate spans (rigid ground)", "float", "nonneg"),
        "continuous": Param(False, "-", "one continuous beam over intermediate supports instead of separate "
                                        "simply supported spans (no gaps)", "bool"),
    },
    "vehicle": {
        "model": Param("sdof", "-", "vehicle model: a script in models/ or a preset (moving_force, sdof, train)",
                       "str"),
    },
    "run": {
        "speed_kmh": Param(100.0, "km/h", "vehicle speed (with run.acceleration: the speed as the front contact "
                                          "enters the first span, t = 0)", "float", "positive"),
        "acceleration": Param(0.0, "m/s^2", "constant acceleration from the front contact's entry onto the first "
                                            "span (t = 0); negative: braking, the train comes to rest at "
                                            "t = -v0 / a and stands there for the rest of the run (it never reverses)", "float"),
        "speed_profile": Param("", "-", "CSV of any other speed history (header t,v: s, m/s; t from 0 at the "
                                        "front contact's entry, increasing; v >= 0, linear in between, held after the "
                                        "last row), relative to the scenario; replaces run.speed_kmh and "
                                        "run.acceleration (leave both unset)", "str"),
        "dt": Param(0.001, "s", "time step (and the output grid), or \"auto\": the coarsest step whose measured "
                                "error meets run.tolerance, searched from paper Eq. 13's 1 / (10 v n_upper) "
                                "at the run's highest speed v "
                                "(with run.verify = \"off\": Eq. 13 itself)", "float|auto", "positive"),
        "t_end": Param("auto", "s", "duration, or \"auto\": until the last contact leaves the bridge, plus "
                                    "run.tail (a train that comes to rest before: until it stops, plus run.tail)",
                       "float|auto", "positive"),
        "tail": Param("auto", "s", "with t_end = \"auto\": free vibration after the last contact leaves the bridge; "
                                   "\"auto\" = one period of the first mode + the 30 Hz filter's settle time (0.1 s)",
                      "float|auto", "nonneg"),
        "tolerance": Param("auto", "%", "the accuracy every judged channel must have (paper Eq. 17 RMSD against "
                                        "the converged solution, measured by step halving with run.verify; the "
                                        "unfiltered acceleration peak is estimated and warned about, not judged: "
                                        "docs/verification.md); \"auto\": 2 %", "float|auto", "positive"),
        "verify": Param("on", "-", "solution verification: \"on\" repeats the run at dt/2 (dt/4, ...), "
                                   "reports the finest run with its measured error and refines until "
                                   "run.tolerance holds; \"refuse\" refuses instead of refining; \"off\": "
                                   "the a-priori rules alone", "choice", "on|refuse|off"),
        "allow_large": Param(False, "-", "allow a run above 2 GB of timeseries.csv or 10 minutes of set-up "
                                         "work (runs that cannot fit in memory or on disk are refused anyway)",
                             "bool"),
    },
    "roughness": {
        "class": Param("none", "-", "\"none\", ISO 8608 \"A\" to \"H\", or \"paper\" (G(n0) = 1e-5 m^3)", "choice",
                       "none|A|B|C|D|E|F|G|H|paper"),
        "seed": Param(0, "-", "random seed of the phases", "int", "nonneg"),
        "file": Param("", "-", "CSV profile (header x,r; m), relative to the scenario; overrides class", "str"),
        "n_lower": Param(0.01, "cycles/m", "lowest spatial frequency", "float", "positive"),
        "n_upper": Param(2.83, "cycles/m", "highest spatial frequency", "float", "positive"),
        "bands": Param(1024, "-", "number of harmonic bands N", "int", "positive"),
        "n0": Param(0.1, "cycles/m", "reference spatial frequency", "float", "positive"),
        "waviness": Param(2.0, "-", "PSD exponent w, G(n) = G(n0) (n / n0)^-w", "float", "positive"),
    },
    "contact": {
        "law": Param("unilateral", "-", "wheel-rail contact of every spring that ends on a contact: "
                                        "\"unilateral\" (it only pushes: a wheel can lift off the rail, fly and land; "
                                        "the same numbers as linear while every wheel stays on) or \"linear\" (tied to "
                                        "the rail, pulling too: the paper's model; a run where it pulls says so); "
                                        "docs/vehicles.md", "choice", "unilateral|linear"),
    },
    "output": {
        "stations": Param([], "-", "extra output stations (docs/stations.md): \"span{j}@{fraction}\" (0 < fraction "
                                   "< 1) or \"span{j}@{metres}m\" add {name}.disp, .vel, .acc (m, m/s, m/s^2, up) and "
                                   ".M (N m, sagging positive, EI w'' of the FE); \"support{k}\" (k = 1 .. spans + 1 "
                                   "from the entry) adds {name}.R (N, up, the traffic's share: no gravity on the "
                                   "bridge) and over a continuous beam's interior support .M", "strs"),
    },
    "hybrid": {
        "specimen_car": Param(0, "-", "the carriage tested in the lab (0 = the middle one; 1 for a one-car vehicle)",
                              "int", "nonneg"),
        "contacts_per_actuator": Param(2, "-", "adjacent wheel contacts driven by one vertical actuator", "int",
                                       "positive"),
        "horizontal": Param(True, "-", "horizontal actuators at the specimen's couplers (force control)", "bool"),
        "site": Param("local", "-", "\"local\" (virtual lab: actuator model + virtual specimen) or "
                                    "\"udp://HOST:PORT\" (a remote lab)", "str"),
        "compensation": Param("inverse", "-", "delay compensation: " + ", ".join(COMPENSATIONS[:-1]) + " or "
                              + COMPENSATIONS[-1] + " (inverse: designed on the identified plant, see "
                              "compensation_design)", "choice", "|".join(COMPENSATIONS)),
        "compensation_design": Param("plant", "-", "inverse compensation: \"plant\" = band, taps and notches "
                                                   "designed on the identified plant (the widest band whose loop "
                                                   "check passes), the track's roughness compensated ahead of time "
                                                   "above it (docs/actuator-csi.md; needs plant_file), \"eq15\" = "
                                                   "Eq. 15's inverse over compensation_band_hz", "choice",
                                     "plant|eq15"),
        "plant_file": Param("auto", "-", "the loaded plant the design and the loop check use: \"auto\" = identify "
                                         "it on the site before the test, a path = a file of vbcs identify "
                                         "(relative to the scenario), \"\" = none (Eq. 15, no loop check)", "str"),
        "loop_check": Param("nominal", "-", "before the first command: the compensated loop's growth along the "
                                            "crossing, \"nominal\" = on the lab's identified plant, \"perturb\" = "
                                            "and at the [perturb] box's corners (a plant identified before the lab "
                                            "changed), \"off\"", "choice", "perturb|nominal|off"),
        "loop_limit": Param(400.0, "-", "the loop check refuses a loop that would amplify a disturbance more "
                                         "than this over the crossing (measured: Case 2's draws ran up to 362, "
                                         "lifted a wheel at 1241)", "float", "positive"),
        "identify_period": Param(1.0, "s", "identification: the multisine's period (its line spacing 1 / period)",
                                 "float", "positive<=60"),
        "identify_band_hz": Param(100.0, "Hz", "identification: its highest line", "float", "positive"),
        "identify_amplitude": Param(1.0e-3, "m", "identification: the largest excursion from the start (and a "
                                                 "quarter of the velocity and acceleration limits at most)", "float",
                                    "positive"),
        "identify_periods": Param(2, "-", "identification: measured periods per block (after one faded in)", "int",
                                  "positive"),
        "identify_max_order": Param(40, "-", "identification: the largest model order tried", "int", "positive"),
        "compensation_order": Param(1, "-", "polynomial extrapolation order (1: rough targets; higher orders "
                                            "amplify the roughness' high-frequency content)", "int", "positive"),
        "compensation_band_hz": Param(6.0, "Hz", "band-limited compensation: invert the actuator only up to this "
                                                 "frequency, roll off beyond (docs/actuators.md); 0 = the exact, "
                                                 "unbounded compensators", "float", "nonneg"),
        "compensation_delay": Param("auto", "s", "delay to compensate; \"auto\": the actuator's low-frequency lag "
                                                 "2 xi / w + tau plus the filter's delay", "float|auto", "nonneg<=1"),
        "actuator": Param("eq15", "-", "virtual lab's actuator model: \"eq15\" (paper Eq. 15, the specimen does not "
                                       "load it) or \"servo_hydraulic\" (valve, oil column, inner loop, pushing the "
                                       "specimen: control-structure interaction; docs/actuator-csi.md) or \"vrths\" "
                                       "(the RTHS benchmark's plant: second-order valve, CSI, 4096 Hz sampling, "
                                       "converters, sensor noise, force capacity)", "choice",
                          "eq15|servo_hydraulic|vrths"),
        "lab_rest": Param("track", "-", "virtual lab: where its specimen's contacts rest before the test: "
                                        "\"track\" (on the roughness under them at t = 0, where the test starts) or "
                                        "\"level\" (at 0, as a lab that knows nothing of the track); the start ramp "
                                        "brings the actuators from their rest to the test's start", "choice",
                          "track|level"),
        "actuator_xi": Param(1.5, "-", "paper Eq. 15 damping ratio: the eq15 actuator, and the model the "
                                       "compensators invert (either actuator)", "float", "positive"),
        "actuator_w": Param(210.0, "rad/s", "paper Eq. 15 circular frequency (as actuator_xi)", "float", "positive"),
        "actuator_tau": Param(0.0005, "s", "paper Eq. 15 pure delay (as actuator_xi)", "float", "nonneg<=1"),
        "servo_valve_time": Param(1.0 / 630.0, "s", "servo_hydraulic: servo-valve time constant (default "
                                                   "1 / (2 xi w) of Eq. 15)", "float", "positive<=1"),
        "servo_valve_flow": Param(6.0e-3, "m^3/s", "servo_hydraulic: valve flow at full opening (rated velocity "
                                                   "= this / servo_area)", "float", "positive"),
        "servo_kp": Param(70.0, "1/m", "servo_hydraulic: inner loop, valve opening per m of displacement error "
                                       "(kp servo_valve_flow / servo_area = w / (2 xi) of Eq. 15)", "float",
                          "positive"),
        "servo_ki": Param(0.0, "1/(m s)", "servo_hydraulic: inner loop integral gain", "float", "nonneg"),
        "servo_kd": Param(0.0, "s/m", "servo_hydraulic: inner loop derivative gain (on the measured "
                                      "displacement)", "float", "nonneg"),
        "servo_area": Param(6.0e-3, "m^2", "servo_hydraulic: piston area", "float", "positive"),
        "servo_bulk_modulus": Param(6.9e8, "Pa", "servo_hydraulic: oil's effective bulk modulus", "float",
                                    "positive"),
        "servo_volume": Param(2.0e-3, "m^3", "servo_hydraulic: total chamber volume (oil column stiffness "
                                             "4 bulk_modulus area^2 / volume)", "float", "positive"),
        "servo_leakage": Param(3.3 * 2.0e-3 / (4.0 * 6.9e8), "m^3/(s Pa)", "servo_hydraulic: leakage coefficient "
                               "(default: the RTHS benchmark's a3 = 4 bulk_modulus leakage / volume = 3.3 1/s)",
                               "float", "nonneg"),
        "servo_piston_mass": Param(30.0, "kg", "servo_hydraulic: moving mass of piston, rod and fixture", "float",
                                   "positive"),
        "servo_damping": Param(0.1 * (4.0 * 6.9e8 * 6.0e-3**2 / 2.0e-3 * 30.0) ** 0.5, "N s/m",
                               "servo_hydraulic: damping of the oil column on the piston (friction, valve "
                               "flow-pressure coefficient; default 5 % of critical on the piston mass)", "float",
                               "nonneg"),
        "servo_delay": Param(0.0005, "s", "servo_hydraulic: command delay (controller and D/A)", "float", "nonneg<=1"),
        "vrths_a1_beta0": Param(2.1283e13, "N/(m s^3)", "vrths: servo-valve and inner loop gain a1 beta0 (the "
                                                        "benchmark's Table 2)", "float", "positive"),
        "vrths_beta1": Param(425.0, "1/s", "vrths: servo-valve s^2 + beta1 s + beta2 (benchmark: 425, sigma 3.3)",
                             "float", "positive"),
        "vrths_beta2": Param(9.9976e4, "1/s^2", "vrths: servo-valve beta2 (benchmark: 9.9976e4, sigma 3.3e3)",
                             "float", "positive"),
        "vrths_a2": Param(4.2297e6, "N/m", "vrths: CSI term a2 s, the oil column's stiffness", "float", "positive"),
        "vrths_a3": Param(3.3, "1/s", "vrths: actuator leakage pole a3 (benchmark: 3.3, sigma 1.3: its normal draws "
                                      "fall below 0 in 0.6 % of draws, so any number is allowed)", "float"),
        "vrths_gain": Param(1.0261, "-", "vrths: the benchmark's DC correction gain on the command", "float",
                            "positive"),
        "vrths_rate": Param(4096.0, "Hz", "vrths: sampling of the plant, converters, sensors and force limit; "
                                          "run.dt x this must be a whole number", "float", "positive"),
        "vrths_adc_bits": Param(18, "-", "vrths: A/D and D/A resolution over the span", "int", "positive"),
        "vrths_adc_span": Param(3.8, "V", "vrths: converters' range +-", "float", "positive"),
        "vrths_m_per_volt": Param(7.89e-3, "m/V", "vrths: LVDT conversion factor (the benchmark's 7.89 mm/V)",
                                  "float", "positive"),
        "vrths_n_per_volt": Param(1096.0, "N/V", "vrths: load cell conversion factor", "float", "positive"),
        "vrths_noise": Param(0.002, "V", "vrths: sensor noise, rms per sample on each channel (0 = none)", "float",
                             "nonneg"),
        "vrths_capacity": Param(8900.0, "N", "vrths: the actuator's force capacity; the force saturates there",
                                "float", "positive"),
        "vrths_piston_mass": Param(30.0, "kg", "vrths: moving mass of piston and fixture under a carriage (the "
                                               "benchmark's frame has it in its 29.13 kg floor)", "float", "positive"),
        "vrths_seed": Param(0, "-", "vrths: seed of the sensor noise", "int", "nonneg"),
        "vrths_noise_source": Param("independent", "-", "vrths: the sensor noise's normals: \"independent\" "
                                                        "(numpy's, one stream per channel) or \"benchmark\" (the "
                                                        "benchmark's Simulink generator from vrths_seed, one sequence "
                                                        "on both channels; seed 0 is its Table 3's)", "choice",
                                    "independent|benchmark"),
        "filter_hz": Param(0.0, "Hz", "low-pass on measured signals (0 = none); its delay is compensated", "float",
                           "nonneg"),
        "pid_kp": Param(0.0, "-", "proportional gain on the tracking error", "float", "nonneg"),
        "pid_ki": Param(0.0, "1/s", "integral gain on the tracking error", "float", "nonneg"),
        "pid_kd": Param(0.0, "s", "derivative gain on the tracking error", "float", "nonneg<=1"),
        "stroke_limit": Param(0.1, "m", "interlock: |command - start| of a vertical actuator (a +-125 mm "
                                        "actuator at mid-stroke; docs/actuators.md)", "float", "positive<=2"),
        "velocity_limit": Param(1.0, "m/s", "interlock: |command rate| (servo-valve flow / piston area; "
                                            "docs/actuators.md)", "float", "positive<=10"),
        "acceleration_limit": Param(250.0, "m/s^2", "interlock: |command second difference| / dt^2 (velocity "
                                                    "limit / servo-valve step time 4 ms; docs/actuators.md)",
                                    "float", "positive<=10000"),
        "force_limit": Param(5.0e5, "N", "interlock: |measured force - start| and |force command|", "float",
                             "positive<=1e8"),
        "tracking_limit": Param(0.02, "m", "interlock: |measured - command| of a vertical actuator (3x the Eq. 15 "
                                           "actuator's lag, 14.8 ms, times the fastest target rate of the shipped "
                                           "cases, 0.41 m/s in case2_160ms; above lag x a 1 m/s actuator's top speed)",
                                "float", "positive<=2"),
        "ramp_time": Param(0.5, "s", "safe stop: time to ramp the actuators back to their start", "float",
                           "positive<=60"),
        "start_ramp_time": Param(2.0, "s", "start ramp: time to bring the actuators from where the lab rests to "
                                           "the test's start before step 1 (about 1.2 x this: its rate builds up "
                                           "over a third of it, so a lightly damped specimen is left nearly at rest)",
                                 "float", "positive<=60"),
        "max_hold": Param(5, "-", "remote site: steps a lost measurement may be held before a safe stop", "int",
                          "nonneg<=100000"),
        "step_timeout": Param(0.0005, "s", "remote site: wait for a measurement per step (--realtime); off real time "
                                           "the first re-send interval", "float", "positive<=10"),
        "link_timeout": Param(10.0, "s", "remote site, off real time: a step waits this long for its measurement "
                                         "(re-sending its command) before the link is declared lost", "float",
                              "positive<=3600"),
        "key_file": Param("", "-", "remote site: the link's key file (hex, mode 0600; relative to the scenario; "
                                   "\"\" = none, loopback only); vbcs lab --make-key FILE makes one", "str"),
    },
    "lab": {  # vbcs lab: the lab's own envelope, enforced on every command whatever the client checked
        "stroke_limit": Param("auto", "m", "|command - rest| of a displacement-controlled actuator; \"auto\": "
                                           "hybrid.stroke_limit", "float|auto", "positive<=2"),
        "velocity_limit": Param("auto", "m/s", "|command step| / dt; \"auto\": hybrid.velocity_limit", "float|auto",
                                "positive<=10"),
        "acceleration_limit": Param("auto", "m/s^2", "|change of the command rate| / dt; \"auto\": "
                                                     "hybrid.acceleration_limit, none without one", "float|auto",
                                    "positive<=10000"),
        "force_limit": Param("auto", "N", "|force command| and |measured force - rest|; \"auto\": hybrid.force_limit",
                             "float|auto", "positive<=1e8"),
        "hold_timeout": Param(10.0, "s", "without a datagram from the client for this long the lab ramps its "
                                         "actuators to rest and ends the session (the watchdog)", "float", "positive<=3600"),
        "ramp_time": Param(0.5, "s", "the lab's ramp to rest when a session ends, at least (longer if its velocity "
                                     "or acceleration limit needs it)", "float", "positive<=60"),
    },
}


def _engine_sections() -> dict:
    from ..engines import ENGINES

    return {name: e.options for name, e in ENGINES.items()}


SECTIONS.update(_engine_sections())

# keys that moved to an engine's own section: (section, key) -> new dotted key
MOVED = {("run", "integrator"): "handcoded.integrator", ("bridge", "modal_cutoff_hz"): "handcoded.modal_cutoff_hz"}


def docs(extra: dict | None = None) -> str:
    """Markdown tables of every key (and of model parameter tables in ``extra``)."""
    out = []
    for section, keys in {**SECTIONS, **(extra or {})}.items():
        out.append(table(section, keys))
        if section == "hybrid":
            out.append(PERTURB_DOC)
    return "\n".join(out)


PERTURB_DOC = """
`[perturb]` (optional): ranges for `vbcs hybrid --perturb [N]` (N default 20), each `"section.key" = [low, high]`
(a number key, in its unit), drawn uniformly per run, e.g. `"vehicle.k" = [1.48e6, 1.71e6]`, or
`{dist = "normal", mean = m, sigma = s}`, drawn normally (a draw outside the key's rule is drawn again),
e.g. `"hybrid.vrths_beta1" = {dist = "normal", mean = 425.0, sigma = 3.3}`."""


def table(title: str, keys: dict) -> str:
    """One Markdown table of keys: default, unit, meaning."""
    out = [f"\n`[{title}]`\n\n| key | default | unit | meaning |\n| --- | --- | --- | --- |"]
    for k, p in keys.items():
        cap = p.rule.partition("<=")[2] if p.kind != "choice" else ""
        out.append(f"| `{k}` | `{p.default!r}` | {p.unit} | {p.doc}" + (f" (at most {cap} {p.unit})" if cap else "") + " |")
    return "\n".join(out)


def model_keys(name: str, scenario=None) -> str:
    """The ``[vehicle]`` keys of one model (a script or a preset), found as a scenario would find it.

    ``scenario``: a scenario file whose ``models/`` folders are searched too (default: only
    ``./models`` and the presets).
    """
    from ..vehicle.models import find_model, model_dirs

    model = find_model(name, model_dirs(scenario), scenario or "vbcs keys")
    return table(f'vehicle: model = "{name}" ({model.source})', model.parameters)
