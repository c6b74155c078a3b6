"""Runs that carry their files: a Dask worker needs no file system shared with the sweep.

The sweep (the client) reads what its runs need, once: the scenario's text and, for every
point, the files the scenario refers to (:func:`dependencies`: a ``roughness.file`` given
relative to the scenario, the ``vehicle.model`` script). They travel to the workers as one
scattered :func:`bundle`; each task names the ones it uses. A worker
(:func:`run_shipped`) lays them out in a temporary folder as they lie around the scenario
(``../data/r.csv`` stays one folder up; scripts go to ``models/`` beside the scenario, the
first place a model is looked for), runs the point there with the same
:func:`~vbcs_mb.sweep.worker.run_point` as every executor, and returns the row with the run's
files (``summary.json``, ``timeseries.csv`` unless ``--no-timeseries``, ``point.json``,
``error.txt``) as bytes; the client writes them into ``OUT/runs/<id>/`` (:func:`store`). The
files name the scenario by the client's path, as a local run's do, so a run gives the same
files on any executor, bit for bit.

A ``roughness.file`` given as an absolute path is left as it is: the workers must see it there.

>>> import tempfile
>>> root = Path(tempfile.mkdtemp())
>>> _layout(root, {"../data/r.csv": b"x,r", "models/m.py": b""}) == root / "s" / "d"
True
"""

from __future__ import annotations

import json
import os
from pathlib import Path, PurePosixPath

RESULT_FILES = ("summary.json", "timeseries.csv", "point.json", "error.txt")


def dependencies(scenario) -> tuple:
    """{name relative to the scenario's folder: absolute path} of the files a loaded
    :class:`~vbcs_mb.scenario.loader.Scenario` reads besides itself, as sorted pairs."""
    from ..vehicle.models import PRESET_SOURCE

    deps = {}
    name = scenario["roughness.file"]
    if name and not Path(name).is_absolute():
        deps[PurePosixPath(os.path.normpath(Path(name).as_posix())).as_posix()] = Path(scenario.path).parent / name
    if scenario.model.source != PRESET_SOURCE:
        script = Path(scenario.model.source)
        deps[f"models/{script.name}"] = script
    return tuple(sorted((k, str(v)) for k, v in deps.items()))


def bundle(plan) -> dict:
    """The scenario (its file name and text) and every file any point needs (name -> bytes), read once."""
    files = {}
    for deps in plan.deps.values():
        for name, path in deps:
            if name not in files:
                files[name] = Path(path).read_bytes()
    return {"scenario": plan.scenario.name, "text": plan.scenario.read_bytes(), "files": files}


def task(plan, point) -> dict:
    """The point's task for a worker: :meth:`Plan.task` (its ``scenario`` and ``out`` are the client's,
    recorded in the files) and the names of the bundle's files it needs."""
    return {**plan.task(point), "files": [name for name, _ in plan.deps.get(point.index, ())]}


def _layout(root: Path, files: dict) -> Path:
    """The scenario's folder inside ``root``, deep enough that every ``../`` of ``files`` stays inside."""
    up = max([0] + [sum(1 for p in PurePosixPath(n).parts if p == "..") for n in files])
    return root.joinpath("s", *["d"] * up)


def run_shipped(t: dict, shipped: dict) -> dict:
    """On a worker: lay out the bundle in a temporary folder, run the point there, return
    ``{"row": its sweep.csv row, "files": {name: bytes}}`` (the files as if run at the client's paths)."""
    import tempfile

    from .worker import run_point

    with tempfile.TemporaryDirectory(prefix="vbcs-task-") as tmp:
        files = {n: shipped["files"][n] for n in t["files"]}
        here = _layout(Path(tmp), files)
        here.mkdir(parents=True)
        for name, data in files.items():
            p = (here / name).resolve()
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        scenario = here / shipped["scenario"]
        scenario.write_bytes(shipped["text"])
        out = Path(tmp) / "run"
        row = run_point({**t, "scenario": str(scenario), "out": str(out)})
        found = {n: (out / n).read_bytes() for n in RESULT_FILES if (out / n).is_file()}
    return {"row": row, "files": _as_at(found, t["scenario"], str(scenario))}


def _as_at(files: dict, client: str, local: str) -> dict:
    """summary.json and point.json naming the scenario by the client's path instead of the worker's
    (re-encoded as :func:`vbcs_mb.output.write_summary` and the worker encode them)."""
    out = dict(files)
    for name in ("summary.json", "point.json"):
        if name in out:
            d = json.loads(out[name])
            if d.get("scenario") == local:
                d["scenario"] = client
            out[name] = (json.dumps(d, indent=2, allow_nan=False) + "\n").encode()
    return out


def store(plan, point, files: dict) -> None:
    """Write a run's files into its folder on the client, as the run itself would have: a run with a summary
    replaces the folder whole (:class:`~vbcs_mb.output.ResultFolder`), a failed one leaves its error.txt."""
    from ..output import ResultFolder

    d = plan.run_dir(point)
    if "summary.json" in files:
        with ResultFolder(d) as tmp:
            for name, data in files.items():
                (tmp / name).write_bytes(data)
        return
    d.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        (d / name).write_bytes(data)
