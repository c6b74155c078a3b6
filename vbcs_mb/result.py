"""What a run returns: the channels as named arrays, and the summary.

>>> import numpy as np
>>> r = Result({"t": np.array([0.0, 0.001]), "span1.mid.disp": np.array([0.0, -1e-6])}, {"status": "complete"})
>>> r["span1.mid.disp"].tolist(), r.status, r.names
([0.0, -1e-06], 'complete', ['span1.mid.disp'])
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Result:
    """``channels``: {name: array}, ``t`` first (s), every channel of the output contract
    (README); ``summary``: the content of ``summary.json``; ``path``: the folder it was
    written to (None when nothing was written). Extra parts of a hybrid test or a
    cross-check (``reference``, the other engine's result) live in ``parts``."""

    channels: dict
    summary: dict
    path: Path | None = None
    parts: dict = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.channels[name]

    def __contains__(self, name: str) -> bool:
        return name in self.channels

    @property
    def t(self) -> np.ndarray:
        return self.channels["t"]

    @property
    def names(self) -> list:
        """The channel names, without ``t``."""
        return [n for n in self.channels if n != "t"]

    @property
    def status(self) -> str | None:
        return self.summary.get("status")

    @property
    def verification(self) -> dict | None:
        """The run's measured error (``summary["verification"]``: docs/verification.md)."""
        return self.summary.get("verification")

    @property
    def warnings(self) -> list:
        """One-line warnings and notices of the run (``summary["warnings"]``)."""
        return list(self.summary.get("warnings") or [])

    def to_dataframe(self):
        """The channels as a pandas DataFrame indexed by ``t`` (s)."""
        import pandas as pd

        return pd.DataFrame({n: v for n, v in self.channels.items() if n != "t"},
                            index=pd.Index(self.channels["t"], name="t"))

    def select(self, patterns=None) -> list:
        """The channel names matching glob ``patterns`` (e.g. ``["span*.mid.disp", "car1.*"]``), in channel
        order; without patterns, every span's midspan displacement."""
        import fnmatch

        patterns = [patterns] if isinstance(patterns, str) else list(patterns or ["span*.mid.disp"])
        names = [n for n in self.names if any(fnmatch.fnmatchcase(n, p) for p in patterns)]
        if not names:
            from .errors import VbcsError

            raise VbcsError(f"no channel matches {', '.join(patterns)}; the result has {', '.join(self.names[:8])}"
                            + (", ..." if len(self.names) > 8 else ""))
        return names

    def compare(self, reference: "Result", channels=None) -> dict:
        """{channel: {"pve", "rmsd", "cc"}} (fractions, paper Eqs. 16-18) of this run against ``reference`` on
        the channels both have (glob ``channels``; default every span's midspan displacement), on the
        reference's time grid where they differ (samples outside it are left out)."""
        from .metrics import compare
        from .plotting import align

        out = {}
        for name in [n for n in self.select(channels) if n in reference]:
            x = align(self.t, self[name], reference.t)
            ok = np.isfinite(x)
            out[name] = compare(x[ok], reference[name][ok])
        return out

    def plot(self, channels=None, reference: "Result | None" = None, labels=None, title=None):
        """A matplotlib Figure: one panel per channel (glob ``channels``; default the midspan displacements) in
        engineering units, against ``reference`` when given (default: a hybrid test's own numerical
        reference, ``parts["reference"]``) with PVE, RMSD and CC in each panel's title. ``fig.savefig(path)``
        writes it; a notebook shows it."""
        from .plotting import overlay

        ref = reference if reference is not None else self.parts.get("reference")
        names = self.select(channels)
        if ref is None:
            labels = labels or (self.summary.get("engine") or "run", "")
            return overlay(names, self.channels, self.channels, labels, title or "", ref_channels=names,
                           against=False)
        names = [n for n in names if n in ref]
        labels = labels or (self.summary.get("engine") or "test", "reference")
        return overlay(names, self.channels, ref.channels, labels, title or f"{labels[0]} against {labels[1]}")

    def write(self, folder) -> Path:
        """Write ``timeseries.csv`` and ``summary.json`` into ``folder`` (atomically, see
        :class:`vbcs_mb.output.ResultFolder`); returns the folder."""
        from .output import ResultFolder

        with ResultFolder(folder) as tmp:
            self.write_into(tmp)
        self.path = Path(folder)
        return self.path

    def write_into(self, folder) -> None:
        """``timeseries.csv`` and ``summary.json`` into an existing (partial) folder, summary last."""
        from .output import TimeseriesWriter, write_summary

        w = TimeseriesWriter(Path(folder) / "timeseries.csv", list(self.channels))
        w.write(np.column_stack(list(self.channels.values())))
        w.close()
        write_summary(Path(folder) / "summary.json", self.summary)
