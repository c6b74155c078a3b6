"""One run of a sweep, and the loop of a local pool process.

``run_point(task)`` loads the scenario with the run's overrides and runs it with
:func:`vbcs_mb.compose.run_scenario` (or :func:`~vbcs_mb.compose.hybrid_scenario`) into
``task["out"]`` (``timeseries.csv``, ``summary.json``: the same code path as ``vbcs run``), adds ``point.json`` (the run's overrides and wall time) and returns
the run's row of sweep.csv. Errors never escape: a failed run returns status
``failed`` and leaves ``error.txt`` beside its other files. Every executor (the local
pool, ``--workers 0``, Dask) calls it, so every run takes the same path, with one BLAS
thread (:func:`vbcs_mb.threads.pin`).

:func:`serve` is a local pool process. It stops

* on SIGTERM (the sweep sends it on Ctrl-C or SIGTERM): a run in progress ends at its
  next step, marked interrupted, its row is sent, and the process exits;
* when its parent dies, even by SIGKILL: an idle process sees its pipe close, a busy one
  its parent pid change (a watcher thread checks every 0.1 s), and it does the same.

A busy process that is leaving is sent SIGTERM by its watcher until the run stops
(``simulate`` stops at its next step and writes its summary); after ``GRACE`` seconds it
exits whatever it is doing.

Module-level imports are kept light so a spawned pool process can pin its threads
before numpy is loaded.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

from ..threads import pin

METRICS = ("daf", "peak_midspan_disp", "peak_midspan_acc", "max_deck_acceleration_30hz",
           "min_contact_force_ratio", "est_error", "verified_dt", "wall_time")
# a hybrid point (``vbcs hybrid --perturb``): the RTHS benchmark's criteria, the worst actuator or span
HYBRID_METRICS = ("J1_ms", "J2", "J3", "J4", "J5", "J6", "J8", "rmsd_midspan", "wall_time")
KINDS = {"run": METRICS, "hybrid": HYBRID_METRICS}


def metric_names(kind: str) -> tuple:
    if kind not in KINDS:
        raise ValueError(f"unknown sweep kind {kind!r}; expected one of {', '.join(KINDS)}")
    return KINDS[kind]
POLL = 0.1  # s, the watcher's period
GRACE = 3.0  # s, after a stop request, before a busy process exits regardless


def run_status(summary: dict) -> str:
    """complete | interrupted | diverged | failed: the summary's ``status`` (in the schema before
    ``status``: interrupted when ``interrupted`` names a signal, else complete)."""
    if "status" in summary:
        return summary["status"]
    return "interrupted" if summary.get("interrupted") else "complete"


def complete(summary: dict) -> bool:
    return run_status(summary) == "complete"


def row_status(summary: dict) -> str:
    """The sweep.csv status of a run from its summary: ok, interrupted (runs again) or failed."""
    return {"complete": "ok", "interrupted": "interrupted"}.get(run_status(summary), "failed")


def stop_reason(summary: dict) -> str:
    """Why a run that is not complete stopped (the signal, the interlock, the divergence), "" if complete."""
    if complete(summary):
        return ""
    return str(summary.get("reason") or summary.get("interrupted") or run_status(summary))


def metrics(summary: dict, wall_time: float | None, kind: str = "run") -> dict:
    """The sweep.csv metrics of one finished run, from its summary."""
    if kind == "hybrid":
        return hybrid_metrics(summary, wall_time)
    peaks = summary.get("peaks") or {}

    def span_max(kind):
        vals = [v for k, v in peaks.items() if k.startswith("span") and k.endswith(f".mid.{kind}")]
        return max(vals) if vals else None

    timing = summary.get("timing") or summary
    ver = summary.get("verification") or {}
    return {
        "est_error": (ver.get("governing") or {}).get("error"),  # %: the governing channel's estimate
        "verified_dt": ver.get("verified_dt"),
        "daf": summary.get("daf"),
        "peak_midspan_disp": span_max("disp"),
        "peak_midspan_acc": span_max("acc"),
        "max_deck_acceleration_30hz": summary.get("max_deck_acceleration_30hz"),
        "min_contact_force_ratio": summary.get("min_contact_force_ratio"),
        "wall_time": wall_time if wall_time is not None else timing.get("wall_time_total"),
    }


def hybrid_metrics(summary: dict, wall_time: float | None) -> dict:
    """J1 (the actuator with the largest |J1|), J2-J5 (largest over the actuators), J6 and J8 (largest NRMS and
    peak error over the spans' midspan displacements), rmsd_midspan (largest paper RMSD, %) of a hybrid run."""
    crit = summary.get("criteria") or {}
    acts = [r for r in (crit.get("actuators") or {}).values() if isinstance(r.get("J1_ms"), (int, float))]

    def worst(rows, key, signed=False):
        vals = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
        if not vals:
            return None
        return max(vals, key=abs) if signed else max(vals)

    num = list((crit.get("numerical") or {}).values())
    rmsd = [m["rmsd"] for ch, m in (summary.get("metrics") or {}).items()
            if ch.startswith("span") and ch.endswith(".mid.disp") and isinstance(m.get("rmsd"), (int, float))]
    return {"J1_ms": worst(acts, "J1_ms", signed=True), "J2": worst(acts, "J2"), "J3": worst(acts, "J3"),
            "J4": worst(acts, "J4"), "J5": worst(acts, "J5"), "J6": worst(num, "nrms"), "J8": worst(num, "peak"),
            "rmsd_midspan": 100.0 * max(rmsd) if rmsd else None,
            "wall_time": wall_time if wall_time is not None else (summary.get("timing") or summary).get("wall_time_total")}


def finished(plan, point) -> dict | None:
    """The row of a finished run of ``plan`` (a :class:`~vbcs_mb.sweep.core.Plan`), read from its files, else None."""
    import json

    d = plan.run_dir(point)
    try:
        summary = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        return None
    if not complete(summary) or summary.get("scenario_sha256") != point.digest \
            or summary.get("engine") != plan.engine:
        return None
    try:
        wall = json.loads((d / "point.json").read_text()).get("wall_time")
    except (OSError, ValueError):
        wall = None
    return {"id": point.id, "status": "ok", "error": "", **metrics(summary, wall, plan.kind)}


def run_point(task: dict) -> dict:
    """Run one point; return {"id", "status": ok|failed|interrupted, "error", **metrics}."""
    import json
    import socket
    import traceback

    from ..resultfolder import remove_from, write_into

    pin()
    out = Path(task["out"])
    for stale in ("error.txt", "point.json"):
        remove_from(out, stale)
    try:
        _preload(task["engine"])
        from ..compose import hybrid_scenario, run_scenario
        from ..scenario.loader import load

        t0 = time.perf_counter()
        started = time.time()
        kind = task.get("kind", "run")
        scenario = load(task["scenario"], list(task["overrides"]))
        result, rec = (hybrid_scenario if kind == "hybrid" else run_scenario)(scenario, task["engine"], out=out)
        rec.check()
        summary = result.summary
    except Exception as e:  # noqa: BLE001 - one failed run must not end the sweep
        message = " ".join(f"{type(e).__name__}: {e}".split())
        try:
            write_into(out, "error.txt", traceback.format_exc())
        except Exception:  # noqa: BLE001 - a full disk, or a folder not vbcs's: the row still says why
            pass
        return {"id": task["id"], "status": "failed", "error": message,
                **dict.fromkeys(metric_names(task.get("kind", "run")))}
    wall = time.perf_counter() - t0
    if task.get("drop_timeseries"):
        remove_from(out, "timeseries.csv")
    point = {"id": task["id"], "scenario": task["scenario"], "overrides": list(task["overrides"]),
             "engine": task["engine"], "wall_time": wall, "started": started, "host": socket.gethostname(),
             "pid": os.getpid()}
    try:
        write_into(out, "point.json", json.dumps(point, indent=2) + "\n")
    except OSError:  # a full disk: the run is finished all the same (its summary is there)
        pass
    return {"id": task["id"], "status": row_status(summary), "error": stop_reason(summary),
            **metrics(summary, wall, task.get("kind", "run"))}


def _preload(engine: str) -> None:
    """Import the run's modules first, so a worker's first run_time is not its import time."""
    import importlib

    from .. import run  # noqa: F401
    from ..scenario import loader  # noqa: F401

    if engine == "handcoded":
        importlib.import_module("vbcs_mb.engines.handcoded")


# --------------------------------------------------------------------------- pool process
class _Worker:
    """A pool process's state, shared by its loop and its watcher thread."""

    def __init__(self, parent: int):
        self.parent = parent
        self.busy = False
        self.terminate = False  # SIGTERM received: leave after the run in progress

    def leaving(self) -> bool:
        return self.terminate or os.getppid() != self.parent

    def watch(self) -> None:
        """Stop a run in progress when leaving; exit regardless ``GRACE`` s later (the loop itself
        returns once idle)."""
        while not self.leaving():
            time.sleep(POLL)
        deadline = time.monotonic() + GRACE
        while time.monotonic() < deadline:
            if self.busy:
                os.kill(os.getpid(), signal.SIGTERM)  # simulate stops at its next step
            time.sleep(POLL)
        os._exit(1)


def serve(conn, parent: int) -> None:
    """A local pool process: run the tasks that arrive on ``conn``, send back each run's row.

    Leaves on None, on SIGTERM (after the run in progress, which that signal also ends), or
    when the sweep (pid ``parent``) is gone: its end of ``conn`` closes, or the parent pid changes.
    """
    pin()
    w = _Worker(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the sweep; a run in progress stops on it too

    def on_term(signum, frame):
        w.terminate = True

    signal.signal(signal.SIGTERM, on_term)
    threading.Thread(target=w.watch, name="vbcs-sweep-watcher", daemon=True).start()
    _preload("handcoded")
    try:
        while not w.leaving():
            if not conn.poll(POLL):
                continue
            task = conn.recv()
            if task is None:
                break
            w.busy = True
            row = run_point(task)
            conn.send(row)
            w.busy = False
    except (EOFError, OSError):  # the sweep is gone
        pass
    os._exit(0)  # skip the interpreter's teardown: 1-2 s with numba and scipy loaded, on a busy machine
