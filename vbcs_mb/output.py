"""Results on disk: ``timeseries.csv`` streamed in blocks, ``summary.json`` at the end.

Rows are written every ``block`` steps and flushed, so an interrupted run keeps
everything computed up to its last block. ``summary.json`` is strict JSON (RFC 8259):
a non-finite number becomes ``null`` and its key is listed in ``"undefined"`` with the
reason. A run writes into a folder beside its destination and moves it into place when
its summary is written (:class:`~vbcs_mb.resultfolder.ResultFolder`), so a folder named like a
result is always a whole run.

A write that fails (a full disk, a file-size limit) raises :class:`OutputError` naming the file
and the cause, and leaves the file as it was before that write: ``timeseries.csv`` ends on its
last whole row, ``summary.json`` is either absent or whole.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from .errors import OutputError
from .resultfolder import ResultFolder, final_name  # noqa: F401 - ResultFolder: where it used to live


class AppendFile:
    """A file written by appending whole pieces (rows, lines): each :meth:`append` either lands whole or
    not at all (the file is cut back to its last whole piece) and raises :class:`OutputError`."""

    def __init__(self, path, header: str):
        self.path = Path(path)
        self.shown = final_name(self.path.parent) / self.path.name  # where it is once its folder is complete
        try:
            self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_APPEND, 0o644)
        except OSError as e:
            raise OutputError(f"cannot write {self.shown}: {e.strerror or e}") from None
        self.size = 0
        self.append(header)

    def append(self, text) -> None:
        data = text.encode("ascii") if isinstance(text, str) else bytes(text)
        done = 0
        try:
            while done < len(data):
                done += os.write(self.fd, data[done:])
        except OSError as e:
            try:
                os.ftruncate(self.fd, self.size)  # back to the last whole piece (needs no space)
            except OSError:
                pass
            raise OutputError(f"cannot write {self.shown}: {e.strerror or e}") from None
        self.size += done

    def close(self, sync: bool = False) -> None:
        if self.fd is not None:
            try:
                if sync:
                    os.fsync(self.fd)
            except OSError:
                pass
            finally:
                os.close(self.fd)
                self.fd = None


class TimeseriesWriter:
    """CSV with a header row; first column ``t`` (s). A failed write raises :class:`OutputError`; the
    file then holds every row before that block (valid CSV) and later writes are refused the same way.

    ``behind=True``: each block is formatted and appended in a thread of its own while the caller goes on
    (:class:`~vbcs_mb.csvqueue.Behind`), its rows left as they are until the next :meth:`write` or
    :meth:`wait`; a failure is raised by the next of them. The same bytes."""

    def __init__(self, path, names, behind: bool = False):
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise OutputError(f"cannot write {self.path}: {e.strerror or e}") from None
        self._f = AppendFile(self.path, ",".join(names) + "\n")
        self._rows = 0
        self.failed = None  # why writing failed, once it has
        self._behind = None
        if behind:
            from .csvqueue import Behind
            from .csvtext import rows_bytes

            self._behind = Behind(self._f.append, lambda block: rows_bytes(block, threads=1))

    @property
    def rows(self) -> int:
        """Rows in the file (handed over and not yet appended: not counted)."""
        return self._rows + (self._behind.rows if self._behind is not None else 0)

    def write(self, block: np.ndarray) -> None:
        if len(block):
            from .csvtext import rows_bytes  # "%.10g" per value, as Python's % formats it, compiled

            if self.failed:
                raise OutputError(self.failed)
            try:
                if self._behind is not None:
                    self._behind.put(block)
                    return
                self._f.append(rows_bytes(block))
            except OutputError as e:
                self.failed = f"{e} (after {self.rows} rows)"
                raise OutputError(self.failed) from None
            self._rows += len(block)

    def wait(self) -> None:
        """Every block handed over in the file (``behind``); raises :class:`OutputError` as :meth:`write`."""
        if self.failed:
            raise OutputError(self.failed)
        if self._behind is not None:
            try:
                self._behind.wait()
            except OutputError as e:
                self.failed = f"{e} (after {self.rows} rows)"
                raise OutputError(self.failed) from None

    def close(self) -> None:
        """Close the file, without an fsync (a block handed over still appended first, ``behind``). A
        result's file needs no fsync for the folder rule (:mod:`vbcs_mb.resultfolder`: a folder named like a
        result is whole): a process that dies, however it dies, leaves what it wrote with the kernel, which
        writes it out. What an fsync of this file alone would add is a guarantee against a power cut, which
        it cannot give without the summary's and the folder's rename synced too (they never were); it cost
        ~35 ms of a Case 2 run (14.7 MB)."""
        try:
            if self._behind is not None:
                self._behind.close()
        finally:
            self._f.close()


def read_timeseries(path) -> dict:
    """timeseries.csv -> {name: array}."""
    path = Path(path)
    with open(path, encoding="ascii") as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2).reshape(-1, len(names))
    return {n: data[:, i] for i, n in enumerate(names)}


def write_summary(path, summary: dict) -> None:
    """Write ``summary`` as strict JSON, atomically (a reader never sees half a file); OutputError if it
    cannot be written (then no summary, and no half-written temporary file, is left)."""
    path = Path(path)
    tmp = path.with_suffix(".json.tmp")
    try:
        tmp.write_text(json.dumps(strict(summary), indent=2, allow_nan=False) + "\n")
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {e.strerror or e}") from None


def strict(summary: dict) -> dict:
    """A copy fit for RFC 8259: numpy scalars and arrays as plain numbers and lists, every
    non-finite number as None, its dotted key listed in ``"undefined"`` (merged with any there).

    >>> strict({"daf": float("nan"), "peaks": {"a": np.float64(1.5)}})
    {'daf': None, 'peaks': {'a': 1.5}, 'undefined': {'daf': 'not a finite number (nan)'}}
    """
    undefined = dict(summary.get("undefined") or {})

    def clean(x, key):
        if isinstance(x, dict):
            return {k: clean(v, f"{key}.{k}" if key else str(k)) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v, f"{key}[{i}]") for i, v in enumerate(x)]
        if isinstance(x, np.ndarray):
            return clean(x.tolist(), key)
        if isinstance(x, np.generic):
            x = x.item()
        if isinstance(x, float) and not math.isfinite(x):
            undefined.setdefault(key, f"not a finite number ({x})")
            return None
        if x is None or isinstance(x, (bool, int, float, str)):
            return x
        return str(x)

    out = clean({k: v for k, v in summary.items() if k != "undefined"}, "")
    if undefined:
        out["undefined"] = undefined
    return out
