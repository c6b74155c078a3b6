"""Sites: where the actuators and the specimen are (OpenFresco's experimental sites).

The interface between the loop and a lab: :class:`Site`, with the :class:`ActuatorSpec` it
drives and the :class:`Daq` it measures. The virtual lab's site is
:class:`vbcs_mb.hybrid.lab.local.LocalSite`, a remote lab's :class:`vbcs_mb.hybrid.link.remote.UdpSite`.

One narrow interface for the virtual lab (``local``) and a remote lab over the
network (``udp://HOST:PORT``). Every step the hybrid loop sends the actuators'
commands (``set_trial``) and reads back what was measured (``get_daq``): trial and
daq, as in OpenFresco's ``setTrialResponse`` / ``getDaqResponse``.

Units: a displacement-controlled actuator's command and measured displacement in m,
its measured force in N; a force-controlled actuator's command in N. Vertical
displacements positive up; vertical forces positive pressing down on the track
(the sign of ``contact{c}.force``); horizontal ones positive forward.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class ActuatorSpec:
    """One actuator of the layout.

    ``kind`` "vertical" drives the contacts ``contacts`` (0-based indices into the
    vehicle's contacts) with one displacement and measures their summed force;
    "horizontal" acts longitudinally at a coupler of carriage ``car`` (``end``
    "front" or "rear") in ``control`` "force" or "disp".
    """

    name: str
    kind: str
    control: str = "disp"
    contacts: tuple = ()
    car: int = 0
    end: str = ""


@dataclass(frozen=True)
class Daq:
    """What the lab measured for step k: per actuator displacement (m) and force (N)."""

    k: int
    t: float
    disp: np.ndarray
    force: np.ndarray


class Site(Protocol):
    actuators: tuple  # of ActuatorSpec
    dt: float

    def connect(self) -> None:
        """Open the site; raise VbcsError at once if it cannot be reached."""

    def arm(self) -> None:
        """Optional: make the site ready to answer every trial within a step (nothing moves); the
        loop calls it after :meth:`connect`, before the first command."""

    def set_trial(self, k: int, t: float, command: np.ndarray) -> None:
        """Send the commands of step k (time t, s) to the actuators."""

    def get_daq(self) -> Daq:
        """The measurements of the last trial step."""

    def close(self) -> None:
        """Bring the actuators to rest and release the site."""
