"""Plan, run and tabulate a sweep; resumable, on local processes or a Dask cluster.

:func:`plan` validates every point of the grid (each is loaded as a scenario) and
names its run; :func:`run_sweep` skips the runs already finished in ``out/runs/``,
executes the others (:mod:`.executors`: a pool of ``workers`` spawned processes, this
process with ``workers=0``, or a Dask distributed cluster, ``scheduler`` = its address
or a ``dask.distributed.Client``), and keeps ``out/sweep.csv`` up to date (rewritten
atomically, at most once a second and at the end).

A run is *finished* when its ``summary.json`` exists, was not interrupted, and
describes the same resolved scenario (``scenario_sha256``) and engine. sweep.csv has
one line per point, in grid order: ``ok`` and ``failed`` runs with their numbers, the
others ``interrupted`` (stopped part-way, data kept) or ``pending`` (not started); those
two are run again next time. After a stop the run folders decide: a run whose summary
is complete is ``ok`` even if its report was lost in the stop.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from . import executors as ex
from .grid import SweepError, expand, format_value, run_id
from .worker import METRICS, finished, metric_names, run_status

FIXED_COLUMNS = ("seed",) + METRICS + ("status", "run_id")


@dataclass
class Plan:
    scenario: Path
    engine: str
    out: Path
    keys: list  # swept keys, --param order
    points: list  # [Point] with digest, scenario_seed and id
    overrides: list = field(default_factory=list)
    seeds: int | None = None
    drop_timeseries: bool = False
    kind: str = "run"  # "run": vbcs run per point; "hybrid": vbcs hybrid per point (worker.KINDS)
    scenarios: dict = field(default_factory=dict, repr=False)  # point index -> Scenario (plan(keep=True))
    deps: dict = field(default_factory=dict, repr=False)  # point index -> the files it reads (portable.dependencies)

    @property
    def metrics(self) -> tuple:
        return metric_names(self.kind)

    @property
    def columns(self) -> list:
        return list(self.keys) + ["seed", *self.metrics, "status", "run_id"]

    def run_dir(self, point) -> Path:
        return self.out / "runs" / point.id

    def task(self, point) -> dict:
        return {"id": point.id, "scenario": str(self.scenario), "overrides": list(point.overrides),
                "engine": self.engine, "out": str(self.run_dir(point).resolve()),
                "drop_timeseries": self.drop_timeseries, "kind": self.kind}


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: rows (grid order) and counts."""

    plan: Plan
    rows: dict  # point index -> row dict
    executed: int = 0  # runs completed now (ok, failed or interrupted)
    skipped: int = 0  # runs found finished
    failed: int = 0
    interrupted: bool = False
    stopped: set = field(default_factory=set)  # point indices whose runs were interrupted
    wall_time: float = 0.0
    plots: list = field(default_factory=list)
    envelope: list = field(default_factory=list)  # vbcs envelope: its table
    notes: list = field(default_factory=list)  # lines for the user (another sweep was in the folder)

    def to_dataframe(self):
        """The sweep's table as a pandas DataFrame: sweep.csv's columns and rows (grid order; the swept keys
        with their values as swept, ``seed`` the roughness seed of each run, the metrics as floats, NaN where
        a run has none, ``status``, ``run_id``)."""
        import pandas as pd

        rows = table_rows(self.plan, self.rows, self.stopped)
        for p, line in zip(self.plan.points, rows):
            line.update(dict(p.values))  # the values as swept, not as text
            for m in self.plan.metrics:
                line[m] = float(line[m]) if line[m] != "" else float("nan")
        return pd.DataFrame(rows, columns=self.plan.columns)

    @property
    def csv(self) -> Path:
        return self.plan.out / "sweep.csv"


def plan(scenario, axes, seeds=None, overrides=(), engine="handcoded", out="results/sweep",
         drop_timeseries=False, keep=False) -> Plan:
    """Validate the grid (every point is loaded as a scenario) and give each run its id.

    ``keep`` keeps each point's loaded :class:`~vbcs_mb.scenario.loader.Scenario` in
    ``Plan.scenarios`` (the fast path builds its set-ups from them)."""
    from ..resultfolder import check_destination
    from ..scenario.loader import load, parse_override

    check_destination(Path(out), "sweep")  # at once: an --out a sweep must not write into (run_sweep locks it)
    scenario = Path(scenario).resolve()
    keys = [k for k, _ in axes]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise SweepError(f"--param {dup} is given twice")
    if seeds is not None and seeds < 1:
        raise SweepError(f"--seeds: expected a positive whole number, got {seeds}")
    set_keys = {".".join(parse_override(scenario, o)[:2]) for o in overrides}
    for k in keys:
        if k in set_keys:
            raise SweepError(f"--param {k} is also given with --set")
    if seeds is not None and ("roughness.seed" in keys or "roughness.seed" in set_keys):
        raise SweepError("--seeds sets roughness.seed: do not also --param or --set it")
    if not axes and seeds is None:
        raise SweepError("nothing to sweep: give --param KEY --values LIST and/or --seeds N")
    from .portable import dependencies

    points, kept, deps = [], {}, {}
    for p in expand(list(axes), seeds, overrides):
        s = load(scenario, list(p.overrides))
        digest = s.digest()
        points.append(replace(p, digest=digest, scenario_seed=s["roughness.seed"], id=run_id(p, digest, engine)))
        deps[p.index] = dependencies(s)
        if keep:
            kept[p.index] = s
    return Plan(scenario, engine, Path(out), keys, points, list(overrides), seeds, drop_timeseries, scenarios=kept,
                deps=deps)


def run_sweep(plan: Plan, workers=None, scheduler=None, progress=True, on_row=None) -> SweepResult:
    """Run every unfinished point of ``plan``; write sweep.csv; return a :class:`SweepResult`. ``plan.out``
    is checked and locked first (:func:`~vbcs_mb.resultfolder.sweep_folder`: never a folder vbcs did not
    write, never one another vbcs is writing); ``notes`` says when it held another sweep."""
    from ..resultfolder import sweep_folder

    lock = sweep_folder(plan.out)
    try:
        return _run_sweep(plan, workers, scheduler, progress, on_row)
    finally:
        lock.release()


def previous_sweep(plan: Plan) -> list:
    """A note when ``plan.out`` holds another sweep than ``plan`` (its sweep.csv is about to be replaced)."""
    try:
        old = json.loads((plan.out / "sweep.json").read_text())
    except (OSError, ValueError):
        return []
    same = ("scenario", "engine", "set", "params", "seeds")
    new = {"scenario": str(plan.scenario), "engine": plan.engine, "set": plan.overrides,
           "params": {k: [format_value(v) for v in vals] for k, vals in _axes(plan).items()}, "seeds": plan.seeds}
    if not isinstance(old, dict) or all(old.get(k) == new[k] for k in same):
        return []
    params = ", ".join(f"{k} = {','.join(map(str, v))}" for k, v in (old.get("params") or {}).items())[:200]
    return [f"--out {plan.out} held another sweep ({old.get('runs', '?')} runs of {old.get('scenario')}"
            f"{': ' + params if params else ''}): its table is replaced by this one's; the runs in runs/ are kept, "
            f"and reused where they match"]


def _run_sweep(plan: Plan, workers, scheduler, progress, on_row) -> SweepResult:
    t0 = time.perf_counter()
    notes = previous_sweep(plan)
    write_manifest(plan, "dask" if scheduler is not None else ("local" if workers == 0 else "process-pool"))
    res = SweepResult(plan, {}, notes=notes)
    todo = []
    for p in plan.points:
        row = finished(plan, p)
        if row is None:
            todo.append(p)
        else:
            res.rows[p.index] = row
    res.skipped = len(plan.points) - len(todo)
    writer = _Table(plan)
    writer.write(res.rows, res.stopped, force=True)
    bar = _progress(len(plan.points), res.skipped, progress)
    by_id = {p.id: p for p in todo}

    def accept(row):
        p = by_id[row["id"]]
        res.executed += 1
        if row["status"] == "interrupted":
            res.interrupted = True
            res.stopped.add(p.index)
        else:
            res.rows[p.index] = row
            res.failed += row["status"] == "failed"
        bar.update(1)
        if res.failed:
            bar.set_postfix(failed=res.failed, refresh=False)
        writer.write(res.rows, res.stopped)
        if on_row is not None:
            on_row(p, row)

    try:
        with ex.sigterm_as_interrupt():
            if not todo:
                pass
            elif scheduler is not None:
                ex.run_dask(plan, todo, scheduler, accept)
            elif workers == 0:
                ex.run_here(plan, todo, accept, lambda: res.interrupted)
            else:
                ex.run_pool(plan, todo, workers or os.cpu_count() or 1, accept)
    except KeyboardInterrupt:
        res.interrupted = True
    finally:
        bar.close()
        if res.interrupted:
            _reconcile(plan, res)
        writer.write(res.rows, res.stopped, force=True)
        res.wall_time = time.perf_counter() - t0
    return res


def _reconcile(plan: Plan, res: SweepResult) -> None:
    """After a stop, the files are the truth: a run whose row was lost in the stop but whose
    summary is complete is finished; one with an interrupted summary is marked so."""
    for p in plan.points:
        if p.index in res.rows:
            continue
        row = finished(plan, p)
        if row is not None:
            res.rows[p.index] = row
            res.stopped.discard(p.index)
        elif _interrupted_on_disk(plan, p):
            res.stopped.add(p.index)


def _interrupted_on_disk(plan: Plan, point) -> bool:
    try:
        s = json.loads((plan.run_dir(point) / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    return run_status(s) == "interrupted" and s.get("scenario_sha256") == point.digest


def _progress(total, done, enabled):
    try:
        from tqdm import tqdm
    except ImportError:
        return _NoBar()
    return tqdm(total=total, initial=done, unit="run", desc="sweep", file=sys.stderr, disable=not enabled,
                dynamic_ncols=True, smoothing=0.1)


class _NoBar:
    def update(self, n=1):
        pass

    def set_postfix(self, *a, **k):
        pass

    def close(self):
        pass


# --------------------------------------------------------------------------- sweep.csv
class _Table:
    """sweep.csv, rewritten whole through a temporary file and an atomic rename."""

    def __init__(self, plan: Plan, every=1.0):
        self.plan, self.every, self.last = plan, every, 0.0

    def write(self, rows: dict, stopped=(), force=False) -> None:
        now = time.monotonic()
        if not force and now - self.last < self.every:
            return
        self.last = now
        write_csv(self.plan.out / "sweep.csv", self.plan, rows, stopped)


def table_rows(plan: Plan, rows: dict, stopped=()) -> list:
    """One line per point in grid order: its row, or status ``interrupted`` / ``pending`` (not finished)."""
    out = []
    for p in plan.points:
        r = rows.get(p.index)
        if r is None:
            r = {"status": "interrupted" if p.index in stopped else "pending"}
        line = {k: format_value(v) for k, v in p.values}
        line["seed"] = p.scenario_seed
        for m in plan.metrics:
            line[m] = "" if r.get(m) is None else repr(float(r[m]))
        line["status"] = r["status"]
        line["run_id"] = p.id
        out.append(line)
    return out


def write_csv(path: Path, plan: Plan, rows: dict, stopped=()) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=plan.columns, lineterminator="\n")
    w.writeheader()
    w.writerows(table_rows(plan, rows, stopped))
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8", newline="") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_csv(path) -> list:
    """sweep.csv -> list of dicts (strings)."""
    with open(path, encoding="utf-8", newline="") as f:
        return list(csv.DictReader(f))


def write_manifest(plan: Plan, executor: str) -> None:
    """sweep.json: the scenario, engine, --set, values of each --param, seeds, executor and command."""
    m = {"scenario": str(plan.scenario), "engine": plan.engine, "set": plan.overrides,
         "params": {k: [format_value(v) for v in vals] for k, vals in _axes(plan).items()},
         "seeds": plan.seeds, "runs": len(plan.points), "columns": plan.columns,
         "executor": executor, "command": sys.argv}
    tmp = plan.out / "sweep.json.tmp"
    tmp.write_text(json.dumps(m, indent=2, default=str) + "\n")
    os.replace(tmp, plan.out / "sweep.json")


def _axes(plan: Plan) -> dict:
    axes: dict = {k: [] for k in plan.keys}
    for p in plan.points:
        for k, v in p.values:
            if v not in axes[k]:
                axes[k].append(v)
    return axes
