"""The writer in a child process ("spawn"), fed through a multiprocessing queue.

``put`` returns at once (the queue's feeder thread pickles and sends). Every wait is bounded:
:meth:`ChildWriter.close` polls for the child's answer in short slices, gives up as soon as the
child has died or after ``timeout`` s, and only then joins the queue's feeder thread (which,
once the child has drained the queue, has nothing left to send; otherwise it is cancelled).
The child ignores SIGINT (the run stops cleanly and closes the recording) and closes the file
by itself if the parent dies. An error in it comes back as one line, :class:`RecordingError`.
"""

from __future__ import annotations

import time
import traceback
from pathlib import Path

import numpy as np

from ..errors import RecordingError
from .writer import RrdWriter

POLL = 0.2  # s: slices of the waits for the child


def _one_line(tb: str) -> str:
    """The last line of a traceback: 'TypeError: ...'."""
    lines = [ln for ln in tb.strip().splitlines() if ln.strip()]
    return lines[-1].strip() if lines else "unknown error"


class ChildWriter:
    """An RrdWriter in a child process (the live view has its own process: :mod:`vbcs_mb.record.live`)."""

    def __init__(self, path, layout, timeout=300.0):
        import multiprocessing as mp
        import signal
        import threading

        ctx = mp.get_context("spawn")
        self.path, self.timeout = Path(path) if path else None, timeout
        self.queue = ctx.Queue()
        self.back, child_end = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_child_main, args=(str(path), layout, self.queue, child_end),
                                name="vbcs-rerun-writer", daemon=True)
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:  # the child starts with SIGINT ignored, so a Ctrl-C during its start-up cannot kill it
            self.proc.start()
        finally:
            if main:
                signal.signal(signal.SIGINT, old)
        child_end.close()
        self.rows_logged = self.frames_logged = 0
        self.closed = False
        self.error = None

    def what(self) -> str:
        return f"rerun recording {self.path}"

    def _fail(self, line: str, details: str = "") -> RecordingError:
        if self.error is None:
            self.error = RecordingError(f"{self.what()} failed in its writer process: {line}")
            self.error.details = details
        return self.error

    def _recv(self):
        """The child's next message; a closed pipe (the child died) reads as its exit."""
        try:
            return self.back.recv()
        except (EOFError, OSError):
            self.proc.join(2.0)
            return ("error", f"the writer process ended (exit code {self.proc.exitcode}) before closing the file", "")

    def _check(self) -> None:
        while self.back.poll():
            msg = self._recv()
            if msg[0] == "error":
                raise self._fail(msg[1], msg[2])

    def put(self, msg) -> None:
        if self.error is not None:
            raise self.error
        self._check()
        self.queue.put(msg)

    def log_block(self, t, rows) -> None:
        self.put(("block", np.array(t, dtype=float), np.array(rows, dtype=float)))

    def log_geometry(self, t, rows, deck=None, surface=None) -> None:
        self.put(("geometry", np.asarray(t, dtype=float), np.asarray(rows, dtype=float), deck, surface))

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self.error is None:
            self.queue.put(("close",))
        end, msg = time.monotonic() + self.timeout, None
        while msg is None and self.error is None:
            if self.back.poll(POLL):
                msg = self._recv()
            elif not self.proc.is_alive():
                msg = ("error", f"the writer process ended (exit code {self.proc.exitcode}) before closing the file",
                       "")
            elif time.monotonic() > end:
                self.proc.terminate()
                msg = ("error", f"no answer from the writer process within {self.timeout:g} s", "")
        if msg is not None and msg[0] == "done":
            self.queue.close()
            self.queue.join_thread()  # the child drained the queue: nothing left to send
            self.rows_logged, self.frames_logged = msg[1], msg[2]
            return
        self.queue.cancel_join_thread()  # the child will not read the rest: do not wait to send it
        self.queue.close()
        if msg is not None:
            self._fail(msg[1], msg[2] if len(msg) > 2 else "")
        if self.proc.is_alive():
            self.proc.join(2.0)
        raise self.error


def _child_main(path, layout, queue, back) -> None:
    """The writer process: log what the queue brings until "close" (or the parent is gone), then close."""
    import multiprocessing as mp
    import queue as queues
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C stops the run; the parent then closes us

    def answer(msg):
        try:
            back.send(msg)
        except OSError:  # the parent has gone: nobody to tell
            pass

    writer = None
    try:
        writer = RrdWriter(path, layout)
        parent = mp.parent_process()
        while True:
            try:
                msg = queue.get(timeout=1.0)
            except queues.Empty:
                if parent is not None and not parent.is_alive():
                    break
                continue
            if msg[0] == "block":
                writer.log_block(msg[1], msg[2])
            elif msg[0] == "geometry":
                writer.log_geometry(*msg[1:])
            else:
                break
        writer.close()
        answer(("done", writer.rows_logged, writer.frames_logged))
    except BaseException:  # report anything, then still try to leave a readable file
        tb = traceback.format_exc()
        answer(("error", _one_line(tb), tb))
        if writer is not None:
            try:
                writer.close()
            except Exception:
                pass
