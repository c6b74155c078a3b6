"""The library API: what the command line does, from a script or a notebook.

>>> # doctest: +SKIP
>>> import vbcs_mb.api as vb
>>> sc = vb.load("scenarios/case1.toml", run={"speed_kmh": 140, "dt": 5e-4}, roughness={"class": "C"})
>>> res = vb.run(sc)                                   # in memory: no files
>>> res.summary["daf"], res["span1.mid.disp"].min()
>>> df = res.to_dataframe()                            # pandas, indexed by t
>>> hyb = vb.hybrid(sc, compensation="inverse")        # the virtual lab
>>> hyb.summary["metrics"]["span1.mid.disp"]["rmsd"]
>>> vb.run(sc, out="results/fast")                     # and on disk, as `vbcs run` does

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


def _scenario(scenario):
    from .threads import pin

    pin()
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


def vrths(out=None, cases=(1, 2, 3, 4), seed: int = 0, perturb: int | None = None, perturb_seed: int = 0,
          t_end=None, progress=None, seeds: int = 1) -> dict:
    """The RTHS benchmark (Silva et al. 2020) through the hybrid layer: its frame's building ``cases``,
    its sample controller, its plant (:mod:`vbcs_mb.hybrid.lab.vrths`, sensor noise seed ``seed``) and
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
    setup = sc.to_setup()
    allow_large = allow_large or sc["run.allow_large"]
    for name in engines:
        check_resources(setup, name, out=out, allow_large=allow_large, runs=2, log=log)
    results, recordings = {}, []
    stem = Path(sc.path).stem if getattr(sc, "path", None) else "scenario"
    with folder(out) as tmp:
        for name in engines:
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
          scheduler=None, progress=False, drop_timeseries=False):
    """A parameter sweep: ``axes`` = [(key, [values]), ...] (a grid), ``seeds`` roughness seeds per
    point; runs on ``workers`` local processes (0: here) or a Dask ``scheduler``. Returns the
    sweep's result (rows per point; ``.csv`` is the table). A loaded scenario's own values (those
    set with :func:`load`'s keywords or overrides) are kept in every run, except the swept keys."""
    from .sweep.core import plan, run_sweep

    path, given = (scenario.path, _given(scenario, axes, seeds)) if hasattr(scenario, "to_setup") else (scenario, [])
    pl = plan(path, axes, seeds, [*given, *overrides], engine, out, drop_timeseries)
    return run_sweep(pl, workers=workers, scheduler=scheduler, progress=progress)


def _given(scenario, axes, seeds) -> list:
    """The ``section.key=value`` overrides that turn the scenario's file into ``scenario`` (what was set on
    it after loading), leaving out the keys the sweep sets itself."""
    from .scenario.loader import load as _load
    from .sweep.grid import toml_literal

    base, swept = _load(scenario.path).values, {k for k, _ in axes} | ({"roughness.seed"} if seeds else set())
    return [f"{section}.{key}={toml_literal(value)}" for section, table in scenario.values.items()
            for key, value in table.items()
            if f"{section}.{key}" not in swept and base.get(section, {}).get(key, object()) != value]
