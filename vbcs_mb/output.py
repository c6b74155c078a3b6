"""Results on disk: ``timeseries.csv`` streamed in blocks, ``summary.json`` at the end.

Rows are written every ``block`` steps and flushed, so an interrupted run keeps
everything computed up to its last block. ``summary.json`` is strict JSON (RFC 8259):
a non-finite number becomes ``null`` and its key is listed in ``"undefined"`` with the
reason. A run writes into a folder beside its destination and moves it into place when
its summary is written (:class:`ResultFolder`), so a folder named like a result is
always a whole run.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

import numpy as np

from .errors import VbcsError


class TimeseriesWriter:
    """CSV with a header row; first column ``t`` (s)."""

    def __init__(self, path, names):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._f.write((",".join(names) + "\n").encode("ascii"))
        self.rows = 0

    def write(self, block: np.ndarray) -> None:
        if len(block):
            from .csvtext import rows_bytes  # "%.10g" per value, as Python's % formats it, compiled

            self._f.write(rows_bytes(block))
            self._f.flush()
            self.rows += len(block)

    def close(self) -> None:
        if not self._f.closed:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()


def read_timeseries(path) -> dict:
    """timeseries.csv -> {name: array}."""
    path = Path(path)
    with open(path, encoding="ascii") as f:
        names = f.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2).reshape(-1, len(names))
    return {n: data[:, i] for i, n in enumerate(names)}


def write_summary(path, summary: dict) -> None:
    """Write ``summary`` as strict JSON, atomically (a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(strict(summary), indent=2, allow_nan=False) + "\n")
    os.replace(tmp, path)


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


class ResultFolder:
    """Write a result into ``DEST.partial`` and move it to ``DEST`` when done.

    ``with ResultFolder(dest) as tmp:`` yields the partial folder (emptied first: what is
    there is a crashed earlier attempt). On leaving the block, with or without an
    exception, whatever has a ``summary.json`` replaces ``dest`` (an earlier result there
    is removed); an empty partial folder is removed; one with data but no summary (a crash
    before the summary) is left as ``DEST.partial`` and ``dest`` is untouched. So ``dest`` holds either the previous
    complete result or this one, never a mixture; a killed run leaves ``DEST.partial``.
    ``dest`` that exists and is not a folder is refused before anything is written.
    """

    def __init__(self, dest):
        self.dest = Path(dest)
        self.partial = self.dest.with_name(self.dest.name + ".partial")
        if self.dest.exists() and not self.dest.is_dir():
            raise VbcsError(f"--out {self.dest}: expected a folder, but it is an existing file")
        if self.dest.parent.exists() and not self.dest.parent.is_dir():
            raise VbcsError(f"--out {self.dest}: expected a folder, but {self.dest.parent} is a file")

    def __enter__(self) -> Path:
        if self.partial.exists():
            shutil.rmtree(self.partial) if self.partial.is_dir() else self.partial.unlink()
        self.partial.mkdir(parents=True)
        return self.partial

    def __exit__(self, *exc):
        if (self.partial / "summary.json").is_file():
            self.commit()
        elif self.partial.is_dir() and not any(self.partial.iterdir()):
            self.partial.rmdir()  # nothing was computed (e.g. the engine could not be built)
        return False

    def commit(self) -> None:
        old = self.dest.with_name(self.dest.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        if self.dest.exists():
            os.replace(self.dest, old)
        os.replace(self.partial, self.dest)
        if old.exists():
            shutil.rmtree(old)
