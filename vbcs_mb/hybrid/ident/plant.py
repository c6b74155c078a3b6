"""The identified plant: a discrete state-space model of the loaded lab, and its file (``plant.json``).

Inputs: the commands of the displacement-controlled actuators (m, deviations from their start);
outputs: their measured displacements (m), then their measured forces (N, pressing down),
deviations from the start, the DAQ of the same step (the measurement at the end of the step the
command was held over). So at z = e^(i 2 pi f dt)

    y_k = C x_k + D u_k,  x_{k+1} = A x_k + B u_k,   G(z) = D + C (z I - A)^-1 B,

the plant as the loop sees it, hold and delays included. :meth:`IdentifiedPlant.displacement` is
the displacement block G_d (n x n), :meth:`~IdentifiedPlant.force` the force block G_F.

The file (JSON, ``"format": "vbcs-plant"``, ``"version": 1``):

| field | meaning |
| --- | --- |
| ``dt`` | s, the loop's step the model is discrete at |
| ``actuators`` | names of the inputs (the displacement-controlled actuators), in order |
| ``outputs`` | ``"<act>.disp"`` (m) for each, then ``"<act>.force"`` (N) |
| ``order``, ``A``, ``B``, ``C``, ``D`` | the model (nested lists, SI) |
| ``modes`` | the continuous poles: ``hz``, ``damping`` (-), ``growth_per_s``, ``pole_rad_s`` |
| ``fit`` | ``nrmse`` (the model against the measured response, all channels, scaled), ``nrmse_disp``, ``nrmse_force``, ``scores`` ([order, mean squared residual, AIC]) |
| ``measured`` | ``f_hz`` and the measured response ``re``, ``im`` (lines x outputs x inputs) |
| ``excitation`` | the experiment (:meth:`~.excite.Excitation.summary`) |
| ``site``, ``scenario`` | where and of what it was measured |
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import VbcsError
from .fit import response

__all__ = ["IdentifiedPlant", "load_plant", "FORMAT"]

FORMAT, VERSION = "vbcs-plant", 1


@dataclass
class IdentifiedPlant:
    dt: float
    actuators: tuple
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    modes: list = field(default_factory=list)
    fit: dict = field(default_factory=dict)
    measured: dict = field(default_factory=dict)  # f_hz, G (lines, r, m) complex
    excitation: dict = field(default_factory=dict)
    site: str = ""
    scenario: str = ""

    @property
    def n(self) -> int:
        return len(self.actuators)

    @property
    def order(self) -> int:
        return self.A.shape[0]

    @property
    def outputs(self) -> list:
        return [f"{a}.disp" for a in self.actuators] + [f"{a}.force" for a in self.actuators]

    def response(self, f) -> np.ndarray:
        """G (lines, 2n, n) at f (Hz)."""
        return response(self.A, self.B, self.C, self.D, f, self.dt)

    def displacement(self, f) -> np.ndarray:
        """G_d (lines, n, n): measured displacement per command."""
        return self.response(f)[:, : self.n]

    def force(self, f) -> np.ndarray:
        """G_F (lines, n, n): measured force (N, pressing down) per command (m)."""
        return self.response(f)[:, self.n:]

    def own(self, f) -> np.ndarray:
        """The mean of the actuators' own displacement channels (lines,): what one compensator inverts."""
        G = self.displacement(f)
        return np.einsum("lii->l", G) / self.n

    def lightly_damped(self, f_min=0.0, f_max=np.inf, damping=0.1) -> list:
        """The modes between f_min and f_max Hz with damping below ``damping``."""
        return [m for m in self.modes if f_min < m["hz"] <= f_max and m["damping"] < damping]

    def to_json(self) -> dict:
        G = self.measured.get("G")
        meas = {} if G is None else {"f_hz": np.asarray(self.measured["f_hz"]).tolist(),
                                     "re": np.real(G).tolist(), "im": np.imag(G).tolist()}
        return {"format": FORMAT, "version": VERSION, "dt": self.dt, "actuators": list(self.actuators),
                "outputs": self.outputs, "order": self.order, "A": self.A.tolist(), "B": self.B.tolist(),
                "C": self.C.tolist(), "D": self.D.tolist(), "modes": self.modes, "fit": self.fit, "measured": meas,
                "excitation": self.excitation, "site": self.site, "scenario": self.scenario}

    def save(self, path) -> Path:
        from ...output import write_summary

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_summary(path, self.to_json())
        return path

    @classmethod
    def from_json(cls, d: dict, where="plant file") -> "IdentifiedPlant":
        if d.get("format") != FORMAT or d.get("version") != VERSION:
            raise VbcsError(f"{where}: not a {FORMAT} version {VERSION} file (format {d.get('format')!r}, "
                            f"version {d.get('version')!r})")
        try:
            A, B, C, D = (np.array(d[k], dtype=float) for k in "ABCD")
            acts = tuple(d["actuators"])
            n, order = len(acts), A.shape[0] if A.ndim == 2 else -1
            if A.shape != (order, order) or B.shape != (order, n) or C.shape != (2 * n, order) or D.shape != (2 * n, n):
                raise ValueError(f"A {A.shape}, B {B.shape}, C {C.shape}, D {D.shape} for {n} actuators")
            if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
                raise ValueError("a matrix is not finite")
            dt = float(d["dt"])
            meas = d.get("measured") or {}
            G = np.array(meas["re"]) + 1j * np.array(meas["im"]) if meas else None
        except (KeyError, TypeError, ValueError) as e:
            raise VbcsError(f"{where}: malformed: {e}") from None
        return cls(dt, acts, A, B, C, D, d.get("modes", []), d.get("fit", {}),
                   {"f_hz": np.array(meas.get("f_hz", [])), "G": G} if G is not None else {},
                   d.get("excitation", {}), d.get("site", ""), d.get("scenario", ""))


def load_plant(path, dt=None, actuators=None) -> IdentifiedPlant:
    """Read a plant file; with ``dt`` and ``actuators`` (names) it must be of this test's loop."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise VbcsError(f"{path}: no such plant file (make one with vbcs identify SCENARIO --out {path})") from None
    except (OSError, ValueError) as e:
        raise VbcsError(f"{path}: cannot read the plant file: {e}") from None
    plant = IdentifiedPlant.from_json(d, str(path))
    if dt is not None and abs(plant.dt - dt) > 1e-12 * dt:
        raise VbcsError(f"{path}: identified at dt = {plant.dt:g} s, this test runs at {dt:g} s: identify again")
    if actuators is not None and tuple(actuators) != plant.actuators:
        raise VbcsError(f"{path}: identified for actuators {', '.join(plant.actuators)}, this test drives "
                        f"{', '.join(actuators)}: identify again")
    return plant
