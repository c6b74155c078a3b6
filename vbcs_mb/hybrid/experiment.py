"""Assembling and running a hybrid test (OpenFresco's roles: site, setup, control).

:func:`assemble` takes a scenario and builds the test: the numerical substructure (the
engine without the specimen carriage), the experimental setup (:mod:`.rig`), the site
(:func:`~.link.remote.open_site`: the virtual lab or a remote one), the controller and the
command gate. :func:`run_test` runs it through :func:`vbcs_mb.run.simulate`, brings the
actuators back to their start through the gate whatever ended the test, runs the fully
numerical reference and writes the report. ``vbcs lab`` serves :func:`lab_site`.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..engines import make_engine
from ..errors import DivergedError, HybridStopped, OutputError, RunFailed, ScenarioError, VbcsError
from ..estimate import check_resources
from ..output import write_summary
from ..resultfolder import final_name
from ..pacing import Signals
from ..provenance import Provenance
from ..run import simulate
from ..verified import VerificationRefused, reference_run
from .config import HybridConfig
from .control import LoopController
from .gate import AuditLog, CommandGate, Limits, ramp_to_safe
from .lab.local import LocalSite
from .lab.specimen import VehicleSpecimen
from .link.auth import link_key
from .link.remote import open_site, parse_site_url
from .link.remote import site_options as remote_options
from .loop import HybridDriver
from .prepare import prepare, prepared_summary, write_identification
from .preview import preview_of
from .report import coupling_displacements, criteria_table, reference_table, tracking_table
from .rig import ExperimentalSetup


@dataclass
class Experiment:
    scenario: object
    setup: object  # the full Setup (every carriage): what the reference and the report use
    config: HybridConfig  # the [hybrid] section, with the command line's choices
    exp_setup: ExperimentalSetup
    engine: object  # the numerical substructure
    site: object
    controller: LoopController
    gate: CommandGate
    driver: HybridDriver = None
    engine_name: str = "handcoded"
    prepared: object = None  # :class:`~.prepare.Prepared`: the plant, the design, the loop check


def specimen_car(setup, cfg: HybridConfig, path) -> int:
    n = setup.vehicle.n_cars
    car = cfg.specimen_car or (n + 1) // 2
    if car > n:
        raise ScenarioError(path, "hybrid.specimen_car", f"expected 1..{n} (the vehicle has {n} carriages), got {car}")
    return car


def limits(cfg: HybridConfig) -> Limits:
    return Limits(cfg.stroke_limit, cfg.velocity_limit, cfg.acceleration_limit, cfg.force_limit, cfg.tracking_limit)


def experimental_setup(setup, cfg: HybridConfig, path) -> ExperimentalSetup:
    car = specimen_car(setup, cfg, path)
    return ExperimentalSetup.for_car(setup.vehicle, car, cfg.contacts_per_actuator, cfg.horizontal)


def actuator_bank(cfg: HybridConfig, dt, n):
    """The virtual lab's actuators: paper Eq. 15, discretised exactly at dt."""
    from .lab.actuator import ActuatorModel

    return ActuatorModel(*cfg.eq15, dt, n)


def virtual_lab(setup, cfg: HybridConfig, exp_setup: ExperimentalSetup) -> LocalSite:
    """The removed carriage's own model, at rest on the roughness under it at t = 0
    (``hybrid.lab_rest = "track"``) or with its contacts at 0 ("level"), loaded by the actuator model
    ``hybrid.actuator`` names: paper Eq. 15 ("eq15"), servo-hydraulic with control-structure
    interaction ("servo_hydraulic", :mod:`.lab.csi`) or the RTHS benchmark's plant ("vrths",
    :mod:`.lab.vrths`)."""
    _, own = setup.vehicle.without_car(exp_setup.car)
    acts = exp_setup.actuators
    xs = np.array([c.x for c in own.contacts])
    w0 = np.asarray(setup.profile(xs), dtype=float) if cfg.lab_rest == "track" else np.zeros(len(xs))
    specimen = VehicleSpecimen(own, acts, w0=w0, law=setup.contact_law)
    if cfg.actuator == "servo_hydraulic":
        from .lab.csi import ServoLab
        from .lab.servo import ServoParams

        return LocalSite(acts, ServoLab(ServoParams.from_hybrid(cfg), specimen, setup.dt, cfg.eq15, setup.t_end))
    if cfg.actuator == "vrths":
        from .lab.vrths import VrthsParams, VrthsPlant
        from .lab.vrths_vehicle import VehicleLoad

        p = VrthsParams.from_hybrid(cfg)
        return LocalSite(acts, VrthsPlant(p, VehicleLoad(specimen, p.piston_mass), setup.dt, setup.t_end))
    return LocalSite(acts, actuator_bank(cfg, setup.dt, len(acts)), specimen)


def lab_site(scenario) -> LocalSite:
    """The virtual lab of a scenario: what ``vbcs lab`` serves."""
    setup = scenario.to_setup()
    cfg = HybridConfig.from_scenario(scenario)
    return virtual_lab(setup, cfg, experimental_setup(setup, cfg, scenario.path))


def corner(sc, cfg):
    """A [perturb] corner of the test (the loop check's): its Setup, experimental setup and, on the
    virtual servo-hydraulic lab, the lab's own exact model there (None otherwise)."""
    st = sc.to_setup()
    c = HybridConfig.from_scenario(sc, cfg.compensation, cfg.site)
    xs = experimental_setup(st, c, sc.path)
    if c.site == "local" and c.actuator == "servo_hydraulic":
        from .ident.model import servo_model

        return st, xs, servo_model(virtual_lab(st, c, xs).plant)
    return st, xs, None


def link_options(scenario, cfg, realtime, key_file, site_options=None) -> dict:
    """A remote site's keywords for :func:`~.link.remote.open_site` (the link's key and timing, then
    ``site_options``); none for the virtual lab."""
    try:
        remote = parse_site_url(cfg.site).scheme != "local"
    except VbcsError as e:
        raise ScenarioError(scenario.path, "hybrid.site", str(e)) from None
    return {**remote_options(cfg, realtime, link_key(key_file, scenario)), **(site_options or {})} if remote else {}


def assemble(scenario, engine_name="handcoded", site_url=None, compensation=None, site_options=None,
             realtime=False, key_file=None, reference=True, out=None, allow_large=False, log=None) -> Experiment:
    """Build the test of ``scenario`` (not started: the site is connected, nothing is sent). A remote
    site gets the link's key (``key_file``, else ``hybrid.key_file``) and its timing for ``realtime``
    (:func:`~.link.remote.site_options`); ``site_options`` override those keywords. Before the engine is
    built the test (and its ``reference`` run) is estimated (:func:`~vbcs_mb.estimate.check_resources`:
    ``out``, ``allow_large`` or ``run.allow_large``, ``log``)."""
    setup = scenario.to_setup()
    cfg = HybridConfig.from_scenario(scenario, compensation, site_url)
    band_max = 0.5 / setup.dt / 3.0  # the band-limiting low-pass sits at 3 x the band, below Nyquist
    band_min = 2.0 / (2 * np.pi * 3.0 * FILTER_DELAY)  # its order-3 delay 2 / (2 pi 3 band) at most FILTER_DELAY
    if cfg.compensation_band_hz and not band_min <= cfg.compensation_band_hz < band_max:
        raise ScenarioError(scenario.path, "hybrid.compensation_band_hz", f"expected 0 (the exact compensators) or "
                                                                         f"from {band_min:.3g} Hz (a roll-off delay of "
                                                                         f"at most {FILTER_DELAY:g} s) to below "
                                                                         f"{band_max:g} Hz at dt = {setup.dt:g} s, got "
                                                                         f"{cfg.compensation_band_hz:g}")
    check_filter(cfg, setup.dt, scenario.path)
    xs = experimental_setup(setup, cfg, scenario.path)
    rest, own = setup.vehicle.without_car(xs.car)
    # the driver's channels: at most 4 per actuator (one per 1+ contacts, 2 horizontal), 1 per specimen body
    check_resources(setup, engine_name, extra_channels=4 * (len(own.contacts) + 2) + len(own.bodies),
                    runs=2 if reference else 1, out=out, allow_large=allow_large or scenario["run.allow_large"],
                    log=log)
    engine = make_engine(engine_name, replace(setup, vehicle=rest))
    options = link_options(scenario, cfg, realtime, key_file, site_options)

    def make_site():
        return open_site(cfg.site, xs.actuators, setup.dt, lambda: virtual_lab(setup, cfg, xs), **options)

    n = len(xs.actuators)
    lag = actuator_bank(cfg, setup.dt, n).lag
    try:
        prep = prepare(scenario, setup, cfg, xs, make_site, lambda d: LoopController(n, cfg, setup.dt, lag, d),
                       limits(cfg), lambda sc: corner(sc, cfg), log)
    except BaseException:
        engine.close()
        raise
    site = make_site()
    site.connect()
    if hasattr(site, "arm"):  # ready to answer the first command in time (a fresh lab's first step is slow)
        try:
            site.arm()
        except BaseException:
            site.close()
            engine.close()
            raise
    controller = LoopController(n, cfg, setup.dt, lag, prep.design)
    if prep.design is not None and prep.design.preview > 0:
        controller.preview = preview_of(setup, xs, prep.plant, prep.design, controller.ctl.compensator)
    gate = CommandGate(xs.actuators, limits(cfg), setup.dt)
    exp = Experiment(scenario, setup, cfg, xs, engine, site, controller, gate, engine_name=engine_name, prepared=prep)
    channels = site.channels() if hasattr(site, "channels") else ()
    exp.driver = HybridDriver(engine, site, controller, xs, gate, channels)
    return exp


FILTER_DELAY = 1.0  # s: the most delay a low-pass on the measured signals may add (as compensation_delay)


def check_filter(cfg: HybridConfig, dt: float, path) -> None:
    """``hybrid.filter_hz``: 0 (none), or a cutoff below the Nyquist frequency whose delay, sqrt(2) / (2 pi fc)
    for the order-2 Butterworth, is at most FILTER_DELAY (fc >= 0.225 Hz): a lower cutoff filters out the
    test itself and its compensated delay would be beyond any actuator's."""
    fc = cfg.filter_hz
    lowest = np.sqrt(2.0) / (2 * np.pi * FILTER_DELAY)
    if fc and not lowest <= fc < 0.5 / dt:
        raise ScenarioError(path, "hybrid.filter_hz", f"expected 0 (no filter) or a cutoff from {lowest:.3g} Hz "
                                                      f"(a delay of at most {FILTER_DELAY:g} s) to below the Nyquist "
                                                      f"frequency {0.5 / dt:g} Hz at dt = {dt:g} s, got {fc:g}")


def run_test(exp: Experiment, out=None, realtime=False, reference=True, on_step=None, log=None, status=None):
    """Run the assembled test; return its :class:`~vbcs_mb.result.Result` (``parts["reference"]``:
    the reference run). Whatever ends it (the end, an interlock, the lab link, a signal, a
    divergence, an unexpected error), the actuators are ramped to their start through the gate
    (paced to dt with ``realtime``), the site is closed and the summary, with its ``hybrid``
    section, is written; a test that did not complete raises :class:`HybridStopped` (or
    DivergedError / RunFailed) after that.

    Signals (SIGINT or SIGTERM, counted together): the first stops the test after the current
    step; the second (the first, if the test ended otherwise) is reported and the ramp goes on to
    its end; a third ends the ramp at once (the actuators hold the last accepted command). A
    signal during the reference run ends it, its metrics then undefined. ``log``: where such
    notices go (default stderr). ``status(text)``: the state of the test as it changes (the live
    view's): "complete", or "ramping to safe: why" then "stopped: why".
    """
    log = log or (lambda msg: print(f"vbcs: {msg}", file=sys.stderr, flush=True))
    status = status or (lambda text: None)
    out = Path(out) if out is not None else None
    gate, site = exp.gate, exp.site
    error, unsaved = None, ""
    with Signals() as sig:
        try:
            if out is not None:
                out.mkdir(parents=True, exist_ok=True)
                gate.audit = AuditLog(out / "commands.csv", exp.exp_setup.actuators)
                write_identification(exp.prepared, out, exp.exp_setup.actuators)
            try:
                exp.driver.start(exp.engine, exp.config.start_ramp_time, realtime, lambda: sig.first)
                result = simulate(exp.engine, out, Provenance.of(exp.scenario), driver=exp.driver, realtime=realtime,
                                  summary_setup=exp.setup, on_step=on_step, signals=sig)
            except (DivergedError, RunFailed) as e:
                result, error = e.result, e
            except VbcsError as e:  # an input/output error mid-test (a full disk): the ramp, then one line
                ramp = _safe_ramp(exp, sig, log, realtime)
                e.args = (f"{e}; safe ramp {'completed' if ramp['completed'] else ramp['reason']}",)
                raise
            except BaseException:  # a defect: the actuators still go back through the gate before it propagates
                ramp = _safe_ramp(exp, sig, log, realtime)
                log(f"after an unexpected error: safe ramp {'completed' if ramp['completed'] else ramp['reason']}")
                raise
            stop = None if result.status == "complete" else result.summary.get("reason")
            status("complete" if stop is None else f"ramping to safe: {stop}")
            ramp = _safe_ramp(exp, sig, log, realtime)
            if stop is not None:
                forced = "" if ramp["completed"] else f"; safe ramp not completed: {ramp['reason']}"
                status(f"stopped: {stop}{forced}")
        finally:
            site.close()
            if gate.audit is not None:
                gate.audit.close()
        s = result.summary
        s["hybrid"] = _section(exp, ramp)
        if "realtime" in s["timing"]:
            s["timing"]["realtime"].update(_paced(s["hybrid"]))
        audit = gate.audit
        if audit is not None and audit.failed:  # the ramp ran all the same; its lines went to the summary
            said = audit.failed in str(s.get("reason"))
            unsaved = (("" if said else f"; {audit.failed}") + f"; commands.csv holds the {audit.rows} commands "
                       f"before that" + (f", not the ramp's {len(audit.unwritten)}" if audit.unwritten else ""))
        if result.status == "complete" and len(result.t) > 1 and error is None:
            _report(exp, result, out, reference, sig)
        elif result.status != "complete":
            why = f"the test stopped at t = {s['t_end']:.3f} s ({s['reason']})"
            s.setdefault("undefined", {}).update({"tracking": why, "metrics": why, "criteria": why})
        if out is not None:
            try:
                write_summary(out / "summary.json", s)
            except OutputError as e:  # a full disk: the actuators are back (or say why not); say what is missing
                (out / "summary.json").unlink(missing_ok=True)  # the run loop's, without the test's: not a result
                unsaved += f"; {e}: no summary, the folder stays {out}"
    if not ramp["completed"] and (error is not None or result.status == "complete"):
        log(f"warning: the safe ramp to the start did not complete: {ramp['reason']}")
    done = "safe ramp completed" if ramp["completed"] else f"safe ramp not completed: {ramp['reason']}"
    if isinstance(error, RunFailed):  # a file that could not be written, mostly: the ramp's outcome too
        raise RunFailed(f"{error}; {done}{unsaved}", result)
    if error is not None:
        raise error
    where = f" in {final_name(out) if (out / 'summary.json').is_file() else out}" if out is not None else ""
    if result.status != "complete":
        forced = not ramp["completed"]
        raise HybridStopped(f"hybrid test stopped{'' if forced else ' safely'}: {s['reason']}; "
                            f"data up to t = {s['t_end']:.3f} s{where}"
                            + (f"; safe ramp not completed: {ramp['reason']}" if forced else "") + unsaved, result)
    if unsaved:
        raise HybridStopped(f"hybrid test completed ({done}), but not all of it is saved{where}{unsaved}", result)
    return result


def _report(exp, result, out, reference, sig) -> None:
    """The complete test's criteria and, with ``reference``, its metrics against the fully
    numerical reference (undefined with the reason if the reference did not complete)."""
    s, ref, ref_disp = result.summary, None, None
    if reference:
        try:
            ref = reference_run(exp.engine_name, exp.setup, out / "reference" if out else None,
                                Provenance.of(exp.scenario), sig)
        except (DivergedError, RunFailed) as e:
            ref = e.result
        except VerificationRefused as e:  # the lab's test is kept; only its comparison is undefined
            s["reference"] = {"dir": None, "status": "refused"}
            s.setdefault("undefined", {})["metrics"] = f"the reference run was refused: {e}"
            reference, ref = False, None
        if reference:
            _compare(exp, result, out, ref, s)
            ref = result.parts.get("reference")
            ref_disp = coupling_displacements(ref, exp.exp_setup, exp.setup.vehicle) if ref is not None else None
    s["criteria"] = criteria_table(result, exp.exp_setup.actuators, exp.setup.dt, ref, ref_disp)
    s["tracking"] = tracking_table(s["criteria"])


def _compare(exp, result, out, ref, s) -> None:
    """The summary's reference fields and metrics (the reference run complete) or why they are undefined."""
    if ref is not None:
        s["reference"] = {"dir": "reference" if out else None, "status": ref.summary["status"],  # in the folder
                          "real_time_factor": ref.summary["timing"]["real_time_factor"]}
        if ref.summary["status"] != "complete":
            s.setdefault("undefined", {})["metrics"] = (f"the reference run {ref.summary['status']} at t = "
                                                        f"{ref.summary['t_end']:.3f} s ({ref.summary['reason']})")
            ref = None
        else:
            result.parts["reference"] = ref
            s["metrics"] = reference_table(result, ref, exp.exp_setup, exp.setup.vehicle)


def _safe_ramp(exp, sig, log, realtime) -> dict:
    """Ramp through the gate from the last accepted command to the start (run_test: signals)."""
    n0, told = sig.count, []
    presses = (lambda: sig.count) if n0 else (lambda: sig.count + 1)  # the signal that stopped the test is the 1st

    def should_abort(i, n):
        if presses() >= 3:
            return True
        if presses() == 2 and not told:
            told.append(i)
            log(f"finishing the safe ramp of the actuators to their start (at most {(n - i + 1) * exp.gate.dt:.2f} s of "
                f"ramp left); Ctrl-C or SIGTERM again forces exit (the actuators then hold their last command)")
        return False

    ramp = ramp_to_safe(exp.site, exp.gate, exp.gate.start, exp.config.ramp_time, should_abort, realtime)
    ramp["signals"] = sig.names[n0:]  # received during the ramp
    if not ramp["completed"] and presses() >= 3:
        log(f"forced exit: the safe ramp stopped after {ramp['steps']} of at most {ramp['max_steps']} steps")
    return ramp


def _paced(h: dict) -> dict:
    """A paced test's timing beyond the test's steps: both ramps (paced too) and, for a remote site, the lab's
    round trip (TRIAL sent -> DAQ received: the first 20, their worst, the percentiles, the measurements held,
    and what arming measured)."""
    out = {name: {k: h[name].get(k) for k in ("steps", "duration_s", "overruns")}
           for name in ("start_ramp", "safe_ramp") if h.get(name)}
    link = h.get("link")
    if link:
        first = [x for x in link.get("rtt_first_us", []) if x is not None]
        arm = link.get("arm") or {}
        out["lab_round_trip"] = {"p50_us": link.get("rtt_p50_us"), "p99_us": link.get("rtt_p99_us"),
                                 "max_us": link.get("rtt_max_us"), "first_20_us": link.get("rtt_first_us"),
                                 "first_20_max_us": max(first) if first else None, "held": link.get("held"),
                                 "arm_ready_s": arm.get("ready_s"),
                                 "ping_p50_us": (arm.get("ping_rtt_us") or {}).get("p50")}
    return out


def _section(exp, ramp) -> dict:
    cfg, site = exp.config, exp.site
    design = exp.prepared.design if exp.prepared is not None else None
    out = {"specimen_car": exp.exp_setup.car, "site": cfg.site, "compensation": cfg.compensation,
           "compensation_delay": exp.controller.delay,
           "compensation_band_hz": design.band if design is not None else cfg.compensation_band_hz,
           **prepared_summary(exp.prepared),
           "actuators": [a.__dict__ for a in exp.exp_setup.actuators],
           "limits": exp.gate.limits.__dict__, "commands_sent": exp.gate.sent}
    plant = getattr(site, "plant", None)
    if hasattr(plant, "describe"):
        out["actuator"] = plant.describe()
    elif cfg.site == "local":
        out["actuator"] = {"model": "eq15", "xi": cfg.actuator_xi, "w": cfg.actuator_w, "tau": cfg.actuator_tau}
    if hasattr(site, "stats"):
        out["link"] = site.stats()
    out["start_ramp"] = exp.driver.start_ramp
    if exp.gate.audit is not None:
        out["audit"] = exp.gate.audit.state()
    out["safe_ramp"] = ramp
    return out
