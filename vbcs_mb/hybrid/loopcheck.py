"""The loop check: the compensated loop's stability margin, before the first command moves anything.

The loop of a hybrid test closes through the lab and the numerical substructure: command u = H T
(the compensator H on the targets T), the lab's measured forces F = P_F u (the identified
plant's force block, :class:`~.ident.plant.IdentifiedPlant`), and the targets T = R F
(:class:`~.substructure.FrozenSubstructure`, frozen at a vehicle position). Every block is
discrete at the loop's dt, the hold, the lab's delay and the engine's one-step coupling
included, so its return ratio at z = e^(i 2 pi f dt) is

    L(f) = -H(f) R(f) P_F(f)        (n x n: every vertical actuator)

and the margin is the smallest singular value of the return difference I + L over f (the
generalised Nyquist criterion's distance to the critical point; for one actuator |1 + L|, the
distance of the Nyquist curve from -1): a margin m guarantees a gain margin of 1 / (1 - m) and
a phase margin of 2 arcsin(m / 2) at least (0.5: 6 dB and 29 deg). It is checked at ``times``
along the crossing (the specimen's contacts on the bridge) and for every corner of the
``[perturb]`` box, over the identified band; a test whose margin is below ``limit`` is refused
in one line naming the frequency, the margin and what to change.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import VbcsError

__all__ = ["LIMIT", "Margin", "margin", "check_loop", "LoopRefused"]

LIMIT = 0.5  # the least margin accepted: gain margin 6 dB, phase margin 29 deg


class LoopRefused(VbcsError):
    """The compensated loop's margin is below the limit: nothing was sent."""


@dataclass
class Margin:
    value: float  # min over f of sigma_min(I + L)
    hz: float  # where
    t: float  # s, the frozen time of the crossing
    case: str = "nominal"  # or the [perturb] corner
    curve: dict = field(default_factory=dict)  # f, L's eigenvalues at the worst time (for the Nyquist plot)


def frequencies(f_max, dt, count=1500) -> np.ndarray:
    """The check's grid: 0.2 Hz up to f_max (at most 0.45 / dt), denser at low frequency."""
    f_max = min(f_max, 0.45 / dt)
    return np.unique(np.concatenate([np.linspace(0.2, min(10.0, f_max), 200), np.linspace(0.2, f_max, count)]))


def return_ratio(H, R, PF) -> np.ndarray:
    """L = -H R P_F (lines, n, n); H (lines,) the same compensator on every actuator."""
    return -H[:, None, None] * (R @ PF)


def margin(H, sub, PF, f, times, case="nominal") -> Margin:
    """The smallest sigma_min(I + L) over ``times`` and ``f`` (module doc)."""
    worst = None
    n = PF.shape[1]
    for t in times:
        L = return_ratio(H, sub.receptance(t, f), PF)
        s = np.linalg.svd(np.eye(n)[None] + L, compute_uv=False)[:, -1]
        i = int(np.argmin(s))
        if worst is None or s[i] < worst.value:
            worst = Margin(float(s[i]), float(f[i]), float(t), case, {"f": f, "L": L})
    for_plot = worst.curve["L"]
    worst.curve = {"f": f, "eig": np.linalg.eigvals(for_plot)}
    return worst


def check_loop(margins, limit=LIMIT, what="") -> Margin:
    """The worst of ``margins``; :class:`LoopRefused` if it is below ``limit``."""
    m = min(margins, key=lambda x: x.value)
    if m.value < limit:
        where = "" if m.case == "nominal" else f" ({m.case})"
        raise LoopRefused(f"loop check: the compensated loop's margin is {m.value:.3g} at {m.hz:.3g} Hz with the "
                          f"vehicle at t = {m.t:.3g} s{where}, below {limit:g}: nothing was sent; {what}")
    return m
