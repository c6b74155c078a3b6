"""What a run will need, estimated from its Setup before anything big is allocated.

:func:`check_resources` refuses a run that cannot fit in the available memory or disk,
and one above :data:`LIMITS` (2 GB of ``timeseries.csv``, 10 minutes of set-up work)
unless ``run.allow_large = true`` (``--allow-large``), with the estimate and the key
that drives it in the message. It counts, never builds: a few hundred float
operations, so ``bridge.spans = 1e20`` is refused in microseconds.

What is counted (bytes; measured on the 2-core development machine, numpy 2.4, Exudyn 1.13):

- hand-coded engine: the bridge's dense FE matrices (``BridgeBasis`` makes n x n copies
  of M and K, n = the free FE DOFs, and solves each span's eigenproblem), the system
  matrices (bridge modes or FE DOFs plus the vehicle DOFs, dense, 3 of them) and the
  central-difference check (on every FE DOF: the eigenvalues and M^-1), 8 bytes per
  entry: 270 MB measured for one span of 1000 elements with modes, 290 MB without (2000
  DOFs, 32 MB per matrix);
- Exudyn engine: its bridge Jacobian is dense over the bridge nodes' 4 coordinates,
  8 (4 nodes)^2 bytes: 2.08 GB measured for 4000 elements (2.05 GB predicted), 8.26 GB
  for 8000 (8.19 GB);
- roughness: generation 144 B per band (577 MB for 4e6 bands; 160 counted) plus the
  evaluation blocks of 4096 positions x 6 sqrt(bands) complex numbers; the hand-coded
  engine's table of r and r' every 0.02 m of track;
- the time series held in memory, (steps + 1) x channels x 8 bytes (3 times for a
  hybrid test, which reads its result and its reference back), and what the summary
  adds per step (the contact forces, the filtered accelerations, the static crawl);
- ``timeseries.csv``: 14 bytes per value (measured 13.2 for Case 1, 11.0 for Case 2,
  5.1 for the HSLM train, whose channels are mostly 0);
- set-up work (s): the eigenproblems, 4e-9 n^3 (with vectors) and, for central
  differences on every FE DOF, 2e-9 n^3 (values only) and as much for M^-1; the
  roughness table 2e-9 per position and band, generation 3e-7 per band; Exudyn's first step 3e-7 per Jacobian entry (2.1 s for 1.6e7 entries, 9.1 s for
  6.4e7; later steps 1.8 and 10 ms). Timings on that machine, doubled.
"""

from __future__ import annotations

import math
import os
import resource
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from .bridge.stations import channels as station_channels
from .errors import ResourceError

F8 = 8.0  # bytes per float64
CSV_VALUE = 14.0  # bytes per value in timeseries.csv (%.10g and a comma)
TABLE_DX = 0.02  # m, the hand-coded engine's roughness table spacing (engines/coupling.py)
CHUNK = 4096  # positions per roughness evaluation block (roughness.py)


@dataclass(frozen=True)
class Limits:
    """What a run may need: hard (fits the machine) and soft (needs ``run.allow_large``)."""

    output: float = 2e9  # bytes of timeseries.csv allowed without allow_large
    setup_seconds: float = 600.0  # set-up work allowed without allow_large
    memory_fraction: float = 0.9  # of the available memory a run may plan to use
    long_output: float = 1e8  # bytes: above this (or long_memory, long_seconds) the estimate is printed
    long_memory: float = 1e9
    long_seconds: float = 10.0


LIMITS = Limits()


@dataclass(frozen=True)
class Part:
    what: str  # e.g. "time series: 9e+07 steps x 9 channels"
    bytes: float
    key: str  # the scenario key that drives it
    seconds: float = 0.0  # set-up work


@dataclass(frozen=True)
class Estimate:
    steps: float
    channels: int  # values per row of timeseries.csv (t included)
    output: float  # bytes of timeseries.csv (all runs)
    parts: tuple = field(default=())
    steps_key: str = "run.t_end"

    @property
    def memory(self) -> float:
        return sum(p.bytes for p in self.parts)

    @property
    def setup_seconds(self) -> float:
        return sum(p.seconds for p in self.parts)

    @property
    def largest(self) -> Part:
        return max(self.parts, key=lambda p: p.bytes)

    @property
    def slowest(self) -> Part:
        return max(self.parts, key=lambda p: p.seconds)

    def is_long(self, limits: Limits = LIMITS) -> bool:
        return (self.output > limits.long_output or self.memory > limits.long_memory
                or self.setup_seconds > limits.long_seconds)

    def line(self) -> str:
        """One line for the start of a long run."""
        return (f"estimate: {self.steps:.3g} steps x {self.channels} channels; memory {size(self.memory)} "
                f"({self.largest.what}); timeseries.csv {size(self.output)}; set-up about "
                f"{duration(self.setup_seconds)}")


def estimate(setup, engine: str = "handcoded", runs: int = 1, extra_channels: int = 0) -> Estimate:
    """Memory, output and set-up work of running ``setup`` on ``engine`` (``runs`` times, e.g. 2 for a
    hybrid test and its reference, each with ``extra_channels`` more columns at most)."""
    b, v = setup.bridge, setup.vehicle
    steps = setup.t_end / setup.dt if setup.dt > 0 else math.inf
    nv = sum(1 + bool(x.pitches) for x in v.bodies) + max(0, len({x.car for x in v.bodies}) - 1)
    cars = len({x.car for x in v.bodies})
    channels = 1 + 3 * b.spans + nv - max(0, cars - 1) + cars + 2 * len(v.contacts) + extra_channels
    channels += len(station_channels(setup.stations, b))  # output.stations
    rows = (steps + 1) * channels
    skey = steps_key(setup)
    summary = (steps + 1) * (b.spans + len(v.contacts) + 8)  # contact forces, filtered accelerations, crawl
    parts = [Part(f"time series: {steps:.3g} steps of {setup.dt:g} s x {channels} channels",
                  F8 * (rows * (1 if runs == 1 else 3) + summary), skey),
             Part(f"vehicle: {nv} DOFs", F8 * nv * nv * 6 + F8 * nv * len(v.springs), "vehicle.model")]
    table, bands = _roughness(setup, engine)
    parts += bands + [_scaled(p, runs) for p in table + (_handcoded(setup, nv) if engine == "handcoded" else
                                                          _exudyn(setup))]
    return Estimate(steps, channels, CSV_VALUE * rows * runs, tuple(parts), skey)


def check_resources(setup, engine: str = "handcoded", *, out=None, allow_large: bool = False, runs: int = 1,
                    extra_channels: int = 0, limits: Limits | None = None, memory: float | None = None,
                    disk: float | None = None, log=None) -> Estimate:
    """Refuse a run that cannot fit (memory, disk) or is above ``limits`` without ``allow_large``.

    ``out``: the output folder (its file system's free space is checked); ``memory`` and
    ``disk`` override what is available (bytes); ``log(line)`` receives the estimate of a
    long run. Returns the :class:`Estimate`; raises :class:`~vbcs_mb.errors.ResourceError`
    naming the scenario file and the key that drives the largest part.
    """
    limits = limits or LIMITS
    est = estimate(setup, engine, runs, extra_channels)
    src = setup.source
    have = available_memory() if memory is None else memory
    if not est.memory <= limits.memory_fraction * have:
        part = est.largest
        raise ResourceError(src, part.key, f"needs about {size(est.memory)} of memory ({part.what}: "
                                           f"{size(part.bytes)}), {size(have)} available; expected {HINTS[part.key]}")
    series = f"{est.steps:.3g} steps x {est.channels} channels"
    if out is not None or disk is not None:
        free = free_disk(out) if disk is None else disk
        if not est.output <= free:
            raise ResourceError(src, est.steps_key, f"writes about {size(est.output)} of timeseries.csv ({series}), "
                                                    f"{size(free)} free in {out}; expected {HINTS[est.steps_key]}")
    if not allow_large:
        allow = "without run.allow_large = true (or --allow-large)"
        if not est.output <= limits.output:
            raise ResourceError(src, est.steps_key, f"writes about {size(est.output)} of timeseries.csv ({series}), "
                                                    f"more than the {size(limits.output)} allowed {allow}; expected "
                                                    f"{HINTS[est.steps_key]}, or allow it")
        if not est.setup_seconds <= limits.setup_seconds:
            part = est.slowest
            raise ResourceError(src, part.key, f"set-up alone takes about {duration(est.setup_seconds)} ({part.what}), "
                                               f"more than the {duration(limits.setup_seconds)} allowed {allow}; "
                                               f"expected {HINTS[part.key]}, or allow it")
    if log is not None and est.is_long(limits):
        log(est.line())
    return est


HINTS = {
    "run.speed_kmh": "a higher speed or a shorter run.t_end",
    "run.t_end": "a shorter run.t_end",
    "run.dt": "a larger run.dt",
    "bridge.spans": "fewer spans",
    "bridge.span_length": "shorter spans",
    "bridge.elements_per_span": "fewer elements per span",
    "roughness.bands": "fewer bands",
    "vehicle.model": "a smaller vehicle",
}


def steps_key(setup) -> str:
    """The key that makes the run long: the largest of each factor against a usual value."""
    b, v = setup.bridge, setup.vehicle
    ratio = {"run.dt": 1e-4 / setup.dt}
    if setup.t_end > 2 * setup.crossing_time:  # a duration the user chose
        ratio["run.t_end"] = setup.t_end / 10.0
    else:  # the crossing: speed, bridge and vehicle lengths
        ratio |= {"run.speed_kmh": 10.0 / max(setup.v_max, 1e-9), "bridge.spans": b.spans / 10.0,
                  "bridge.span_length": b.span_length / 50.0, "vehicle.model": v.length / 200.0}
    key = max(ratio, key=lambda k: ratio[k])
    return key if ratio[key] > 1 else "run.t_end"  # nothing unusual: the duration


def _bridge_key(b) -> str:
    return "bridge.elements_per_span" if b.elements_per_span >= b.spans else "bridge.spans"


def _handcoded(setup, nv) -> list:
    from .engines import ENGINES, options
    from .engines.modes import estimate_modes, share

    b, opts = setup.bridge, options(ENGINES["handcoded"], setup.options.get("handcoded", {}))
    auto = opts["modal_cutoff_hz"] == "auto"
    cut = 1.0 if auto else float(opts["modal_cutoff_hz"])  # counted, never built (auto: the static rule's count)
    ne, spans = float(b.elements_per_span), float(b.spans)
    n_fe = 2 * spans * ne + (1 - spans if b.continuous else 0.0)
    block = n_fe if b.continuous else 2 * ne
    key = _bridge_key(b)
    what = f"bridge: {n_fe:.3g} FE DOFs, dense"
    parts = [Part(f"{what} M and K", F8 * 2 * n_fe * n_fe + F8 * 2 * spans * n_fe, key, 1e-5 * spans)]
    if cut > 0:
        per = min(block, estimate_modes(b, share(setup), None if auto else cut))
        modes = min(n_fe, per * spans)
        n = modes + nv
        blocks = 1.0 if b.continuous else spans
        parts.append(Part(f"{what} eigenproblems of {block:.3g}", F8 * (7 * block * block + 2 * n_fe * modes), key,
                          4e-9 * blocks * block * block * block))
    else:
        n = n_fe + nv
        parts.append(Part(f"{what} C", F8 * 3 * n_fe * n_fe, key))
    # central differences' check: the modes are known with a cut-off; without, the FE eigenvalues and M^-1
    check = 4e-9 * n_fe * n_fe * n_fe if opts["integrator"] == "central_difference" and not cut > 0 else 0.0
    kd = max(3.0, nv)
    parts.append(Part(f"system: {n:.3g} unknowns, dense", F8 * (6 * n * n + 6 * (kd + 1) * n), key, check))
    return parts


def _exudyn(setup) -> list:
    b = setup.bridge
    nodes = float(b.spans) * b.elements_per_span + (1.0 if b.continuous else float(b.spans))
    entries = (4 * nodes) * (4 * nodes)
    return [Part(f"Exudyn bridge: {4 * nodes:.3g} coordinates, dense Jacobian", F8 * entries * 1.05 + 2e3 * nodes,
                 _bridge_key(b), 3e-7 * entries + 3e-5 * nodes)]


def _roughness(setup, engine) -> tuple:
    """(what each engine builds: the hand-coded roughness table, what the set-up shares: the bands)."""
    p, v = setup.profile, setup.vehicle
    bands = float(getattr(p, "bands", 0))
    travel = setup.travelled(setup.t_end)
    track = v.length + travel + 2 * (1.0 + setup.v_max * setup.dt * 4)
    parts, shared = [], []
    if engine == "handcoded":
        points = track / TABLE_DX + 2
        key = ("vehicle.model" if v.length > travel else "run.speed_kmh" if setup.v_max > 1e3
               else steps_key(setup).replace("run.dt", "run.t_end"))
        per = 120.0 if bands else 48.0
        parts.append(Part(f"roughness table: {points:.3g} points over {track:.3g} m", per * points, key,
                          2e-9 * points * bands if bands else 0.0))
        evaluated = min(points, CHUNK)
    else:
        evaluated = len(v.contacts)
    if bands:
        shared.append(Part(f"roughness: {bands:.3g} bands", 160.0 * bands + 16 * 6 * evaluated * math.sqrt(bands),
                           "roughness.bands", 3e-7 * bands))
    return parts, shared


def _scaled(p: Part, runs: int) -> Part:
    return p if runs == 1 else Part(p.what + f" (x{runs} engines)", p.bytes * runs, p.key, p.seconds * runs)


def available_memory() -> float:
    """Bytes this process may still allocate: MemAvailable, within a cgroup limit and RLIMIT_AS."""
    have = [math.inf]
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                have.append(float(line.split()[1]) * 1024)
    except OSError:
        pages = os.sysconf("SC_AVPHYS_PAGES") if hasattr(os, "sysconf") else -1
        if pages > 0:
            have.append(float(pages) * os.sysconf("SC_PAGE_SIZE"))
    try:
        cg = Path("/sys/fs/cgroup")
        limit = (cg / "memory.max").read_text().strip()
        if limit != "max":
            have.append(float(limit) - float((cg / "memory.current").read_text()))
    except (OSError, ValueError):
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        have.append(float(soft) - _vm_size())
    return max(0.0, min(have))


def _vm_size() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return float(line.split()[1]) * 1024
    except OSError:
        pass
    return 0.0


def free_disk(path) -> float:
    """Free bytes on the file system that will hold ``path`` (its nearest existing parent)."""
    p = Path(path).absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        return float(shutil.disk_usage(p).free)
    except OSError:
        return math.inf


def size(b: float) -> str:
    """Bytes for a message: ``size(9.5e9)`` -> '9.5 GB'."""
    if not b < math.inf:
        return "more than 1e308 B"
    if b >= 1e18:
        return f"{b:.2g} B"
    for unit, scale in (("PB", 1e15), ("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}"
    return f"{b:.0f} B"


def duration(s: float) -> str:
    """Seconds for a message: ``duration(5400)`` -> '1.5 h'."""
    if not s < math.inf:
        return "forever"
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    if s >= 60:
        return f"{s / 60:.3g} min"
    return f"{s:.2g} s"
