"""The library API: what the command line does, from a script or a notebook.

For example (a sketch, not a doctest: the README's copy runs in tests/test_readme.py)::

    import vbcs_mb.api as vb
    sc = vb.load("scenarios/case1.toml", run={"speed_kmh": 140, "dt": 5e-4}, roughness={"class": "C"})
    res = vb.run(sc)                                   # in memory: no files
    res.summary["daf"], res["span1.mid.disp"].min()
    df = res.to_dataframe()                            # pandas, indexed by t
    hyb = vb.hybrid(sc, compensation="inverse")        # the virtual lab
    hyb.summary["metrics"]["span1.mid.disp"]["rmsd"]
    vb.run(sc, out="results/fast")                     # and on disk, as `vbcs run` does

A run (and a sweep's, and a hybrid test's reference) is verified unless ``run.verify = "off"``:
repeated at halved steps, its measured error in ``res.verification`` (``summary["verification"]``),
the finest run reported on the grid asked for, notices in ``res.warnings`` (:mod:`vbcs_mb.verified`;
docs/verification.md). A run whose error cannot be brought within ``run.tolerance`` raises
:class:`~vbcs_mb.errors.VerificationRefused` (a ScenarioError on ``run.dt``: one line).

Every function takes a :class:`~vbcs_mb.scenario.loader.Scenario` or a path, and pins the
numerical libraries to one thread (:func:`vbcs_mb.threads.pin`), so a script gets the
numbers of the command line and of a sweep bit for bit. Files are
written only with ``out`` (a folder, replaced atomically: :class:`~vbcs_mb.output.ResultFolder`);
a ``rerun`` path also records the run for the rerun viewer, and ``live``
(:class:`~vbcs_mb.record.live.LiveOptions`) serves it to rerun's web viewer as it runs
(:class:`vbcs_mb.record.recording`; its address goes to ``log``). A recording that failed
raises :class:`~vbcs_mb.errors.RecordingError` after the results are written.
"""

from __future__ import annotations

from pathlib import Path

from .result import Result


def load(path, overrides=(), **sections):
    """Read a scenario file. ``overrides``: ``"section.key=value"`` strings (as ``--set``); each
    keyword is a section with its values, e.g. ``run={"speed_kmh": 140}``."""
    from .scenario.loader import load as _load

    values = {f"{s}.{k}": v for s, table in sections.items() for k, v in dict(table).items()}
    return _load(path, list(overrides), values)


def scenario(sections: dict, path=None):
    """A scenario built in code, no file needed: ``{section: {key: value}}`` as a TOML file holds it (every key
    left out takes its default), e.g. ``vb.scenario({"bridge": {"span_length": 30.0}, "run": {"speed_kmh": 250}})``;
    ``path``: where it counts as being (its relative files, its ``models/``; default the working directory).
    Every function here takes it as it takes a loaded file."""
    from .scenario.loader import from_dict

    return from_dict(sections, path)


def _pin() -> None:
    from .threads import pin

    pin()


def _scenario(scenario):
    _pin()
    if isinstance(scenario, dict):
        from .scenario.loader import from_dict

        return from_dict(scenario)
    return scenario if hasattr(scenario, "to_setup") else load(scenario)


def run(scenario, engine: str = "handcoded", out=None, rerun=None, realtime: bool = False, allow_large: bool = False,
        log=None, live=None) -> Result:
    """Simulate the crossing of ``scenario`` with ``engine``; a :class:`~vbcs_mb.result.Result`.

    A run too large for the machine, or above :data:`~vbcs_mb.estimate.LIMITS` without
    ``allow_large`` (or the scenario's ``run.allow_large``), is refused before anything big
    is allocated (:func:`~vbcs_mb.estimate.check_resources`); ``log(line)`` gets the estimate
    of a long run (and the live view's address). ``rerun``, ``live``: see the module doc."""
    from .compose import run_scenario

    result, rec = run_scenario(_scenario(scenario), engine, out, rerun, realtime, allow_large, log, live)
    rec.linger(log)  # the live view stays up for late viewers, the results written
    rec.check()  # a failed recording: after the results are written
    return result


def hybrid(scenario, engine: str = "handcoded", site=None, compensation=None, realtime: bool = False,
           reference: bool = True, out=None, rerun=None, key_file=None, site_options=None, allow_large: bool = False,
           log=None, live=None) -> Result:
    """A hybrid test of ``scenario``: one carriage in the (virtual or remote) lab. The result's
    summary adds ``hybrid``, ``tracking`` and ``metrics`` (against the fully numerical reference,
    ``result.parts["reference"]``). ``site``: "local" (the virtual lab) or "udp://HOST:PORT" with
    ``key_file`` (default: the scenario's ``hybrid.key_file``). A test that stops early raises
    :class:`~vbcs_mb.errors.HybridStopped` with the result attached. ``allow_large``,
    ``log``, ``rerun``, ``live``: as for :func:`run` (the test and its reference are estimated
    together; the live view shows the state of the test and the safe ramp)."""
    from .compose import hybrid_scenario

    result, rec = hybrid_scenario(_scenario(scenario), engine, site, compensation, realtime, reference, out, rerun,
                                  key_file, site_options, allow_large, log, live)
    rec.linger(log)
    rec.check()  # a failed recording: after the safe ramp and with the results written
    return result


def check(scenario, engine: str = "handcoded", allow_large: bool = False) -> dict:
    """Check ``scenario`` without running it: load and validate it, build its set-up (bridge, vehicle, profile),
    estimate its memory, disk and time (:func:`~vbcs_mb.estimate.check_resources`) and build ``engine`` (its
    stability and accuracy pre-checks); every refusal raises the one-line error the run would. Returns what was
    found: {"scenario", "engine", "dt", "t_end", "steps", "channels", "memory_bytes", "output_bytes",
    "verify", "tolerance"}."""
    from .engines import make_engine
    from .estimate import check_resources
    from .verified import tolerance_of

    sc = _scenario(scenario)
    setup = sc.to_setup()
    est = check_resources(setup, engine, allow_large=allow_large or sc["run.allow_large"])
    make_engine(engine, setup).close()
    return {"scenario": str(sc.path), "engine": engine, "dt": setup.dt, "t_end": setup.t_end, "steps": int(est.steps),
            "channels": est.channels, "memory_bytes": est.memory, "output_bytes": est.output, "verify": setup.verify,
            "tolerance": tolerance_of(setup, engine)}


def identify(scenario, site=None, out=None, key_file=None, realtime: bool = False, log=None):
    """Identify the loaded plant of ``scenario``'s lab (``site``: "local", the virtual lab, or
    "udp://HOST:PORT" with ``key_file``): an :class:`~vbcs_mb.hybrid.ident.plant.IdentifiedPlant`.
    With ``out`` (a folder): ``out/plant.json`` (the file ``hybrid.plant_file`` reads) and
    ``out/commands.csv`` (every command sent, through the gate)."""
    from .hybrid.identification import identify_scenario

    return identify_scenario(_scenario(scenario), site, out, key_file, realtime, log)


def vrths(out=None, cases=(1, 2, 3, 4), seed: int = 0, perturb: int | None = None, perturb_seed: int = 0,
          t_end=None, progress=None, seeds: int = 1) -> dict:
    """The RTHS benchmark (Silva et al. 2020) through the hybrid layer: its frame's building ``cases``,
    its sample controller, its plant (:mod:`vbcs_mb.hybrid.lab.vrths`, sensor noise seed ``seed`` of the
    benchmark's own generator, :mod:`vbcs_mb.hybrid.lab.vrths_noise`: 0 is its Table 3's realisation) and
    its criteria, against its Table 3 (:mod:`vbcs_mb.studies.vrths`), each J the mean over ``seeds``
    noise realisations (seeds ``seed``, ``seed + 1``, ...); ``perturb`` = n adds n normal
    draws of its perturbed plants per case (seed ``perturb_seed``). With ``out`` (a folder, replaced
    atomically) writes ``vrths.json`` ({"1": {"J1": ..., "J9": ...}, ...}), ``vrths.md`` (ours against
    the published), ``summary.json``. ``progress(line)``: a line per case (and draw)."""
    from .output import ResultFolder
    from .studies.vrths import benchmark
    from .threads import pin

    pin()
    if out is None:
        return benchmark(None, tuple(cases), seed, perturb, perturb_seed, t_end, progress, seeds)
    with ResultFolder(out) as tmp:
        return benchmark(tmp, tuple(cases), seed, perturb, perturb_seed, t_end, progress, seeds)


def crosscheck(scenario, engines=("handcoded", "exudyn"), out=None, rerun=None, allow_large: bool = False,
               log=None):
    """Run ``engines`` on ``scenario`` and compare each with the last (the reference);
    a :class:`~vbcs_mb.crosscheck.Crosscheck`. Every engine's run is estimated before the
    first starts (``allow_large``, ``log``: as for :func:`run`)."""
    from .compose import folder, run_scenario
    from .crosscheck import compare_engines, write_report
    from .estimate import check_resources

    sc = _scenario(scenario)
    results, recordings = {}, []
    stem = Path(sc.path).stem if getattr(sc, "path", None) else "scenario"
    with folder(out, "crosscheck", log) as tmp:
        setup = sc.to_setup()
        allow_large = allow_large or sc["run.allow_large"]
        for name in engines:
            check_resources(setup, name, out=tmp, allow_large=allow_large, runs=2, log=log)
        for name in engines:
            if log:
                log(f"crosscheck: running {name}")
            rrd = None if not rerun else (Path(rerun) if name == engines[0] else
                                          Path(rerun).with_name(f"{Path(rerun).stem}-{name}.rrd"))
            results[name], rec = run_scenario(sc, name, tmp / name if tmp else None, rrd, False, allow_large, None,
                                              None, name=f"{stem} ({name})")
            recordings.append(rec)
        check = compare_engines(setup, results)
        if tmp is not None:
            write_report(tmp, sc, check)
    if out is not None:
        check.path = Path(out)
        for name, r in results.items():
            r.path = Path(out) / name
    for rec in recordings:  # a failed recording: after the report is written
        rec.check()
    return check


def sweep(scenario, axes, seeds=None, overrides=(), engine="handcoded", out="results/sweep", workers=None,
          scheduler=None, progress=False, drop_timeseries=False, fast=False, plots=False, log=None):
    """A parameter sweep (``vbcs sweep``): ``axes`` = [(key, [values]), ...] (a grid), ``seeds`` roughness seeds
    per point, of a path, a loaded scenario or one built in code (:func:`scenario`; written to
    ``out``/scenario-HASH.toml for the points to load); runs on ``workers`` local processes (default: every core;
    0: here) or a Dask ``scheduler``; ``fast``: a moving-force vehicle's runs solved exactly as modal
    oscillators in this process (seconds for hundreds; sweep.csv only, no runs/ folders); ``plots``: also
    daf.png and deck_acceleration.png; ``log(line)``: one line as the runs start. Returns the sweep's result
    (rows per point; ``.csv`` is the table, ``.to_dataframe()``). A loaded scenario's own values (those set with
    :func:`load`'s keywords or overrides) are kept in every run, except the swept keys."""
    from .sweep.study import sweep as _sweep

    _pin()
    path, given = _source(scenario, axes, seeds, out)
    return _sweep(path, axes, seeds, [*given, *overrides], engine, out, workers, scheduler, progress, drop_timeseries,
                  fast, plots, log)


def _source(scenario, axes, seeds, out, kind="sweep") -> tuple:
    """(the file a sweep's points load, the overrides that make it ``scenario``): a path as it is; a loaded
    scenario's own file and what was set on it; a scenario built in code (no file) written to
    ``out``/scenario-HASH.toml (HASH: the first 12 hex digits of the text's SHA-256), resolved, as a file of the
    sweep's folder: only into an ``out`` a sweep may write (not a user's folder), never while another vbcs writes
    there, listed in the folder's marker. Named by its content, a copy is never replaced by another scenario's
    (two sweeps of different scenarios started into one ``out`` at once each load their own)."""
    if isinstance(scenario, dict):
        scenario = _scenario(scenario)
    if not hasattr(scenario, "to_setup"):
        return scenario, []
    if Path(scenario.path).is_file():
        return scenario.path, _given(scenario, axes, seeds)
    from .errors import VbcsError
    from .resultfolder import sweep_folder, write_into
    from .scenario.loader import to_toml

    import hashlib

    text = to_toml(scenario)
    name = f"scenario-{hashlib.sha256(text.encode()).hexdigest()[:12]}.toml"
    lock = sweep_folder(out, kind)  # refused as the sweep itself would be, before anything is written
    try:
        src = write_into(out, name, text, kind)
    except OSError as e:
        raise VbcsError(f"--out {out}: cannot write {name}: {e.strerror or e}") from None
    finally:
        lock.release()
    return src, []


def _given(scenario, axes, seeds) -> list:
    """The overrides that turn the scenario's file into ``scenario`` (what was set on it after loading), without
    the keys the sweep sets itself."""
    return scenario.changes(skip={k for k, _ in axes} | ({"roughness.seed"} if seeds else set()))


def envelope(scenario, trains, speeds, overrides=(), out="results/envelope", progress=False, plots=True,
             design_speed=None):
    """The EN 1991-2 high-speed check (``vbcs envelope``): every HSLM-A train in ``trains`` (e.g. ["A1", "A5"])
    at every speed in ``speeds`` (km/h), each crossing solved exactly as modal oscillators. A sweep result
    with ``envelope`` (per speed, the maximum over the trains and the train that sets it; envelope.csv) and
    ``plots`` (envelope.png unless ``plots`` is false), written to ``out``. ``scenario``: a path (its
    vehicle.model = "hslm"), a loaded scenario or one built in code (its values are kept, as in :func:`sweep`)."""
    from .sweep.envelope import SPEED, TRAIN, run as _envelope

    _pin()
    path, given = _source(scenario, [(TRAIN, trains), (SPEED, speeds)], None, out, "envelope")
    return _envelope(path, trains, speeds, [*given, *overrides], out, progress, plots, design_speed)


def perturbed(scenario, n: int, seed: int = 0, overrides=(), engine="handcoded", out="results/perturb", workers=None,
              scheduler=None, progress=False) -> dict:
    """``vbcs hybrid --perturb N``: ``n`` hybrid tests over draws of the scenario's ``[perturb]`` ranges (the
    plant's parameters around their nominal values), on the sweep machinery; the spread of every tracking and
    performance criterion (``perturb.json``) with the rows. ``scenario``: a path, a loaded scenario or one built
    in code (its values are kept, as in :func:`sweep`)."""
    from .studies.perturb import perturbed as _perturbed

    path, given = _source(scenario, [], None, out)
    return _perturbed(path, n, seed, [*given, *overrides], engine, out, workers, scheduler, progress)


def tables(scenarios="scenarios", out="results/tables", engine: str = "handcoded", log=None, csi: bool = False,
           draws: int = 20, workers=None) -> str:
    """``vbcs tables``: the paper's Tables 5 and 6 for our hybrid tests of ``scenarios``/case1.toml and case2.toml,
    every compensator against its numerical reference, as markdown (also written to ``out``/tables.md, each
    test's files beside it); ``log(line)`` as each test starts. ``csi``: instead every compensator under Eq. 15
    and under the servo-hydraulic actuator, nominal and over ``draws`` perturbed plants on ``workers``
    processes (``out``/csi-tables.md; :mod:`vbcs_mb.studies.csi_tables`)."""
    from .studies.tables import run_tables, written_table

    _pin()
    if csi:
        from .studies.csi_tables import run_csi_tables

        return run_csi_tables(Path(scenarios), Path(out), draws=draws, engine=engine, workers=workers,
                              progress=True)
    return written_table(Path(out), "tables.md", lambda: run_tables(Path(scenarios), Path(out), engine=engine, log=log))


def keys(model=None, scenario=None) -> str:
    """``vbcs keys``: the table of every scenario key (section, default, unit, meaning; the presets' vehicle
    keys after them) as markdown, the text docs/scenario-keys.md is made of; with ``model`` (a script in
    ./models or ``scenario``'s ``models/`` folders, or a preset), only that vehicle model's keys.

    >>> text = keys()
    >>> "| `speed_kmh` |" in text and "`[hybrid]`" in text
    True
    """
    from .scenario.schema import docs, model_keys

    if model:
        return model_keys(model, scenario)
    from .vehicle.presets import PRESETS

    return docs({f"vehicle: model = \"{name}\"": table for name, (table, _) in PRESETS.items()})


def bench(engines=None, cases="case1,case2", repeat: int = 3, command_repeat: int = 5, scenarios=None,
          hybrid: bool = False, table: bool = True, first_run: bool = True, workers: int = 2,
          sweep_speeds: str = "100:300:20", sweep_trains: str | None = None) -> dict:
    """``vbcs bench``: what a user waits for, measured on this machine (:mod:`vbcs_mb.speed`): each engine's
    stepping on ``cases`` (names in ``scenarios``, default ./scenarios), then, with ``table``, the whole
    commands against the import floor, the first run (``first_run``), the verification's cost and a sweep's
    throughput on ``workers`` processes. Prints its tables as it goes (minutes with ``table``); returns
    {"stepping": [{"case", "engine", "us_per_step", "real_time_factor", ...}], "table": markdown or None}."""
    from .speed import BenchOptions
    from .speed import bench as _bench

    opts = BenchOptions(tuple(engines) if engines else None, cases if isinstance(cases, str) else ",".join(cases),
                        repeat, command_repeat, None if scenarios is None else str(scenarios), hybrid, table,
                        first_run, workers, sweep_speeds, sweep_trains or BenchOptions.sweep_trains)
    return _bench(opts)


def serve_lab(scenario, listen: str, key_file=None, overrides=(), limits=None, log=print, alert=None) -> str | None:
    """``vbcs lab``: serve ``scenario``'s virtual lab (actuators and specimen) on ``listen`` ("udp://HOST:PORT";
    off loopback only with a key: ``key_file`` or the scenario's ``hybrid.key_file``) until SIGINT or SIGTERM,
    for a ``vbcs hybrid --site udp://...`` on another host. ``limits``: the lab's own envelope, {"stroke_limit":
    m, "velocity_limit": m/s, "acceleration_limit": m/s^2, "force_limit": N, "hold_timeout": s} (a None value
    or a key left out: the scenario's ``[lab]``). ``log(line)``: the server's lines; ``alert(line)``: the
    operator's warnings (default: stderr). Returns the signal that stopped it; raises
    :class:`~vbcs_mb.errors.VbcsError` if its actuators did not come to rest."""
    from .hybrid.experiment import lab_site
    from .hybrid.link.labrun import limit_overrides, serve
    from .scenario.loader import load_text, to_toml

    extra = [*overrides, *limit_overrides(dict(limits or {}))]
    if isinstance(scenario, (str, Path)):
        _pin()
        sc = load(scenario, extra)
    else:
        sc = _scenario(scenario)
        if extra:  # what was set on it, then these
            sc = load_text(to_toml(sc), sc.path, extra)
    return serve(sc, listen, lab_site, key_file, log, **({"alert": alert} if alert else {}))


def make_key(path):
    """A new random key for the lab link, written to ``path`` (mode 0600; an existing file is never replaced);
    returns the :class:`~vbcs_mb.hybrid.link.auth.Key` (``.id``). Copy it to the other host over a secure
    channel and give both ends the file (``key_file``, ``hybrid.key_file``, ``--key``)."""
    from .hybrid.link.auth import make_key_file

    return make_key_file(path)


def view(path, web=None, web_port: int = 9090, grpc_port: int = 9876, open_browser=None) -> int:
    """``vbcs view``: show a rerun recording (``path``, a .rrd from ``rerun=``) in rerun's native viewer, or with
    no display (``web`` None) or ``web=True`` its web viewer on 127.0.0.1:``web_port`` (the address printed);
    blocks until the viewer is closed or Ctrl-C; returns the exit code (0). A missing or unreadable file raises
    :class:`~vbcs_mb.errors.VbcsError` before anything starts."""
    from .view import view as _view

    return _view(path, web_port, grpc_port, open_browser, web)
