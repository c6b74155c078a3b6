"""``timeseries.csv``'s blocks formatted and appended beside the stepping (:class:`Behind`).

A run's block loop (:func:`vbcs_mb.run.simulate`) alternates two compiled calls that release the GIL:
the stepping of a block (:mod:`vbcs_mb.engines.stepping`) and the CSV text of the block before it
(:func:`vbcs_mb.csvtext.rows_bytes`). Written in turn, the text waits for the steps and the steps for
the text. Here a block handed over is formatted in a thread of its own while the caller steps the next;
when the caller hands over the next block (or ends), it first helps format what is left of the one
before, in row chunks that either thread takes, and waits for its append. So one block is in flight at
a time, the file is appended in order, each block whole, and its bytes are those of writing in turn
(each row's text is its own: ``tests/test_csvqueue.py``).

Where it runs on two free cores, Case 2's 12 blocks of 500 rows x 231 values: each ~11 ms of text in one
thread and ~4 ms of steps; in turn ~10.4 ms a block (the text's two halves in two threads), here ~7.5 ms
(the steps and a third of the text at once, then the rest in two threads).

A failure (a full disk: :class:`~vbcs_mb.errors.OutputError`, or anything the text raises) is kept and
raised in the caller's thread by the next :meth:`Behind.put` or :meth:`Behind.wait`; the file then ends on
the last block appended whole (:class:`~vbcs_mb.output.AppendFile` cuts a failed append back) and later
blocks are refused.
"""

from __future__ import annotations

import threading

import numpy as np

CHUNKS = 8  # row chunks of a block, taken by either thread: the caller's share is what is left when it comes


class _Job:
    """One block's text in :data:`CHUNKS` row chunks; :meth:`work` formats chunks until none is left to take."""

    def __init__(self, block: np.ndarray, fmt):
        edges = sorted({round(i * len(block) / CHUNKS) for i in range(CHUNKS + 1)})
        self.parts = [block[a:b] for a, b in zip(edges[:-1], edges[1:])]
        self.texts = [None] * len(self.parts)
        self.rows, self.fmt = len(block), fmt
        self.taken = self.finished = 0
        self.error = None
        self.cond = threading.Condition()
        self.appended = threading.Event()

    def work(self) -> None:
        while True:
            with self.cond:
                i = self.taken
                if i >= len(self.parts) or self.error is not None:
                    return
                self.taken += 1
            try:
                text, error = self.fmt(self.parts[i]), None
            except BaseException as e:  # noqa: BLE001 - raised again in the caller's thread
                text, error = None, e
            with self.cond:
                self.texts[i] = text
                self.error = self.error or error
                self.finished += 1
                self.cond.notify_all()

    def text(self) -> bytes:
        """The block's whole text, once every chunk taken is finished (raises what formatting raised)."""
        with self.cond:
            while self.finished < self.taken or (self.taken < len(self.parts) and self.error is None):
                self.cond.wait()
        if self.error is not None:
            raise self.error
        return b"".join(self.texts)


class Behind:
    """Blocks appended to ``append`` (a callable taking bytes) in a thread of their own, formatted by ``fmt``
    (a block -> bytes) there and by the caller while it waits. ``rows``: the rows appended so far."""

    def __init__(self, append, fmt):
        self.append, self.fmt = append, fmt
        self.rows = 0
        self.failed = None  # the first failure, raised again by every later put / wait
        self._job = None
        self._todo = []
        self._wake = threading.Condition()
        self._thread = threading.Thread(target=self._loop, name="vbcs-csv-behind", daemon=True)
        self._thread.start()

    def put(self, block: np.ndarray) -> None:
        """Hand over ``block`` (its rows must stay as they are until the next put or wait returns); first the
        block before it is finished (formatted with the caller's help, appended) and its failure raised."""
        self.wait()
        job = self._job = _Job(block, self.fmt)
        with self._wake:
            self._todo.append(job)
            self._wake.notify()

    def wait(self) -> None:
        """Finish the block in flight (help format it, wait for its append); raise the first failure."""
        job, self._job = self._job, None
        if job is not None:
            job.work()
            job.appended.wait()
        if self.failed is not None:
            raise self.failed

    def close(self) -> None:
        """Stop the thread once the block in flight (if any) is done with; raises nothing (see :meth:`wait`)."""
        with self._wake:
            self._todo.append(None)
            self._wake.notify()
        if self._job is not None:
            self._job.work()
        self._thread.join()
        self._job = None

    def _loop(self) -> None:
        while True:
            with self._wake:
                while not self._todo:
                    self._wake.wait()
                job = self._todo.pop(0)
            if job is None:
                return
            try:
                job.work()
                if self.failed is None:
                    text = job.text()
                    self.append(text)
                    self.rows += job.rows
            except BaseException as e:  # noqa: BLE001 - raised again in the caller's thread
                self.failed = self.failed or e
            finally:
                job.appended.set()
