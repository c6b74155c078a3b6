"""Shared by the remote-lab tests: a small virtual lab (first-order actuators on springs), its commands,
a loop that runs a site through them, and a lab server with a key.

Timing on a slow shared machine (loopback round trip ~0.1 ms, stalls of 150 ms seen under load):
a real-time step that must not be held waits STRICT = 2 s for its DAQ; only the steps where a
timeout is provoked wait T = 0.25 s. Off real time (``realtime=False``) a step waits up to
LINK = 30 s, re-sending its TRIAL; nothing is ever held.
"""

import hashlib
import socket

import numpy as np

from vbcs_mb.hybrid.lab.local import LocalSite
from vbcs_mb.hybrid.link.auth import Key
from vbcs_mb.hybrid.site import ActuatorSpec

DT = 1e-3
STRICT = 2.0  # s: real-time step timeout where no step may be held
T = 0.25  # s: step timeout where timeouts are provoked
LINK = 30.0  # s: off real time, the most a step may wait (a loaded machine stalls for 0.15 s, not 30)
# the link's key in these tests: fixed, and not guessable by vbcs's rules (the docs' test-vector key 00..1f is refused
# from a key file)
KEY = Key.from_secret(hashlib.sha256(b"vbcs-mb tests: the lab link's key").digest())
ACTS = (ActuatorSpec("act1", "vertical", "disp", (0, 1)), ActuatorSpec("act2", "vertical", "disp", (2, 3)),
        ActuatorSpec("act3", "horizontal", "force", (), 0, "front"))


class Lag:
    """First-order lag actuators, tau = 5 ms, exact discretisation at dt."""

    def __init__(self, dt=DT, tau=5e-3):
        self.dt, self.a = dt, np.exp(-dt / tau)

    def reset(self, achieved0):
        self.x = np.array(achieved0, dtype=float)

    def step(self, command):
        self.x = self.a * self.x + (1.0 - self.a) * np.asarray(command, dtype=float)
        return self.x.copy()


class Spring:
    """Linear springs k * disp (+ a static preload) on the vertical actuators; a mass pushed by the horizontal one."""

    actuators = ACTS

    def __init__(self, k=2.0e7, preload=-5.0e4, mass=4.0e4, fail_at=None):
        self.k, self.preload, self.mass, self.fail_at = k, preload, mass, fail_at

    def reset(self):
        self.disp = np.zeros(3)
        self.v = 0.0
        self.force = np.array([self.preload, self.preload, 0.0])
        self.steps = 0

    def measure(self):
        return self.disp.copy(), self.force.copy()

    def step(self, applied, dt):
        self.steps += 1
        if self.steps == self.fail_at:
            raise RuntimeError("hydraulic pressure lost")
        self.v += applied[2] / self.mass * dt
        self.disp = np.array([applied[0], applied[1], self.disp[2] + self.v * dt])
        self.force = np.array([self.preload + self.k * applied[0], self.preload + self.k * applied[1], applied[2]])
        return self.measure()


class Recording(LocalSite):
    """A LocalSite that keeps every command it was given: what the lab really applied."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.applied = []

    def set_trial(self, k, t, command):
        self.applied.append((k, np.array(command, dtype=float)))
        super().set_trial(k, t, command)


def make_local(**spring):
    return LocalSite(ACTS, Lag(), Spring(**spring))


def commands(n):
    """Smooth commands: 2 mm at 5 Hz, 1 mm at 3 Hz (at most 63 mm/s), a 1 kN force at 1 Hz."""
    k = np.arange(1, n + 1)[:, None]
    return np.hstack([2e-3 * np.sin(2 * np.pi * 5 * k * DT), -1e-3 * np.cos(2 * np.pi * 3 * k * DT),
                      1e3 * np.sin(2 * np.pi * k * DT)])


def run(site, cmds, connect=True, k0=1, slow=None):
    """(disp, force) per step, rows k = k0, k0 + 1, ...; real time: the steps k in ``slow`` (all if True) wait
    T, the others STRICT."""
    if connect:
        site.connect()
    out = []
    for k, c in enumerate(cmds, start=k0):
        if getattr(site, "realtime", False):
            site.step_timeout = T if slow is True or (slow is not None and k in slow) else STRICT
        site.set_trial(k, k * DT, c)
        d = site.get_daq()
        out.append(np.concatenate([d.disp, d.force]))
    return np.array(out)


def reference(n):
    return run(make_local(), commands(n))


def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def lab_address(url):
    return ("127.0.0.1", int(url.rsplit(":", 1)[1]))


def silent(sock, wait=0.3):
    """Whether nothing arrives on ``sock`` within ``wait`` s (an answer takes ~0.1 ms; 0.3 s leaves room for
    a stalled machine)."""
    sock.settimeout(wait)
    try:
        sock.recv(65536)
    except TimeoutError:
        return True
    return False


def wait_for(predicate, timeout=20.0):
    """Poll ``predicate`` until true (a loaded machine may stall a thread for 0.4 s; 20 s is generous)."""
    import time

    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True
