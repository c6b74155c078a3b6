"""Where a sweep's runs execute: this process, a local pool of spawned processes, or Dask.

Each executor calls ``accept(row)`` once per run that ends (ok, failed or interrupted),
in completion order, and returns when every run has ended. Ctrl-C (or SIGTERM, see
:func:`sigterm_as_interrupt`) raises KeyboardInterrupt out of it, after it stopped
its runs:

* **this process**: ``simulate`` stops the run in progress at its next step;
* **local pool** (:func:`run_pool`): the processes get SIGTERM, runs in progress stop
  at their next step and report, rows arriving within ``grace`` (1 s) are accepted, then
  every process still alive is killed and joined.
  A process also stops by itself when the sweep dies (:mod:`.worker`), so a SIGKILL to
  the sweep leaves no process behind;
* **Dask**: the cluster's futures are cancelled (tasks already running in a worker
  thread run to their end there). Dask workers share no files with the sweep
  (:mod:`.portable`): the tasks carry the scenario and its files, the results come back.

A pool process that dies during a run (killed, out of memory) fails that run (unless
its files show it finished) and is replaced. The pool's processes are spawned without
re-running the caller's script (:func:`without_main`), so a sweep started from a plain
script without an ``if __name__ == "__main__":`` guard, or from stdin, works.
"""

from __future__ import annotations

import os
import signal
import time
from contextlib import contextmanager

from .grid import SweepError
from .worker import METRICS, finished

GRACE = 1.0  # s after a stop request, for the runs in progress to report


@contextmanager
def without_main():
    """Spawn processes that do not import the caller's ``__main__``: a spawned child re-runs the parent's
    script (``__mp_main__``) unless that is a module run with ``-m``; a script without the
    ``if __name__ == "__main__":`` guard would then start the sweep again in every child (multiprocessing
    refuses), and a script read from stdin cannot be re-read at all. The pool's children run
    :func:`.worker.serve` only, which needs nothing of the caller's script."""
    import sys

    main = sys.modules.get("__main__")
    hide = main is not None and getattr(main, "__spec__", None) is None and hasattr(main, "__file__")
    path = main.__dict__.pop("__file__") if hide else None
    try:
        yield
    finally:
        if hide:
            main.__file__ = path


def failed_row(point_id: str, message: str) -> dict:
    return {"id": point_id, "status": "failed", "error": " ".join(message.split()), **dict.fromkeys(METRICS)}


def run_here(plan, todo, accept, stopped) -> None:
    """Every run in this process, one after the other (``--workers 0``); ``stopped()`` ends the loop."""
    from .worker import run_point

    for p in todo:
        accept(run_point(plan.task(p)))
        if stopped():
            break


def run_pool(plan, todo, workers: int, accept, grace: float = GRACE) -> None:
    """The runs on ``workers`` spawned processes (:func:`.worker.serve`), each fed over its own pipe.

    The sweep hands a process its next task when it reports a run, so it always knows
    which run each process holds; nothing is shared between processes (no queue lock a
    killed process could keep).
    """
    import multiprocessing as mp
    from collections import deque
    from multiprocessing.connection import wait

    from .worker import serve

    ctx = mp.get_context("spawn")
    queue, left = deque(todo), {p.id for p in todo}
    by_id = {p.id: p for p in todo}
    held = {}  # our end of each process's pipe -> [process, id of the run it holds or None]
    stopping = []  # non-empty once the sweep is stopping

    def spawn():
        ours, theirs = ctx.Pipe()
        pr = ctx.Process(target=serve, args=(theirs, os.getpid()), daemon=True, name=f"vbcs-sweep-{len(held) + 1}")
        with without_main():
            pr.start()
        theirs.close()
        held[ours] = [pr, None]
        feed(ours)

    def feed(conn):
        task = queue.popleft() if queue else None
        held[conn][1] = task.id if task else None
        try:
            conn.send(plan.task(task) if task else None)
        except OSError:
            lost(conn)

    def lost(conn):
        """A process that died: its run is finished if its files say so, else failed; replace it."""
        pr, tid = held.pop(conn)
        conn.close()
        pr.join(timeout=1.0)
        if tid in left and not stopping:  # (when stopping, the sweep reads the run folders itself)
            left.discard(tid)
            row = finished(plan, by_id[tid])
            accept(row if row is not None else
                   failed_row(tid, f"the worker process died during the run (exit code {pr.exitcode})"))
        if queue:
            spawn()

    def receive(conn) -> None:
        try:
            row = conn.recv()
        except (EOFError, OSError):
            lost(conn)
            return
        held[conn][1] = None
        if row["id"] in left:
            left.discard(row["id"])
            accept(row)

    try:
        for _ in range(min(workers, len(todo))):
            spawn()
        while left and held:
            for conn in wait(list(held), timeout=0.25):
                receive(conn)
                if conn in held:
                    feed(conn)  # its next run, or None: it leaves
        for tid in sorted(left):  # cannot happen while a process is left; never hang on it
            accept(failed_row(tid, "no worker process left to run it"))
        for pr, _ in held.values():
            pr.join(timeout=2.0)  # each has its None by now
    except KeyboardInterrupt:
        stopping.append(True)
        queue.clear()
        for pr, _ in held.values():
            pr.terminate()  # SIGTERM: simulate stops at its next step, the process leaves
        deadline = time.monotonic() + grace
        while held and time.monotonic() < deadline:
            for conn in wait(list(held), timeout=0.05):
                receive(conn)
                if conn in held:
                    held.pop(conn)[0].join(timeout=0.05)
        raise
    finally:
        for pr, _ in held.values():
            if pr.is_alive():
                pr.kill()
        for conn, (pr, _) in held.items():
            pr.join(timeout=1.0)
            conn.close()


def run_dask(plan, todo, scheduler, accept) -> None:
    """The runs as Dask futures, on the cluster at ``scheduler`` (an address or a Client). The workers
    share no file system with the sweep: the scenario and its files travel with the tasks, each run's
    files come back with its row and are written here (:mod:`.portable`)."""
    try:
        from dask.distributed import Client, as_completed
    except ImportError as e:
        raise SweepError(f"--scheduler needs dask.distributed ({e}); pip install distributed") from None
    from . import portable

    own = not hasattr(scheduler, "submit")
    if own:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepError(f"cannot connect to the Dask scheduler at {scheduler}: {e}") from None
    else:
        client = scheduler
    futures = {}
    try:
        [shipped] = client.scatter([portable.bundle(plan)], hash=False)
        futures = {client.submit(portable.run_shipped, portable.task(plan, p), shipped, pure=False): p for p in todo}
        for f in as_completed(list(futures)):
            p = futures.pop(f)
            try:
                done = f.result()
            except Exception as e:  # noqa: BLE001 - a lost worker fails its run
                accept(failed_row(p.id, f"{type(e).__name__}: {e}"))
                continue
            finally:
                f.release()
            portable.store(plan, p, done["files"])
            accept(done["row"])
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        if own:
            client.close()


@contextmanager
def sigterm_as_interrupt():
    """SIGTERM stops a sweep like Ctrl-C (a KeyboardInterrupt in the main thread)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)
