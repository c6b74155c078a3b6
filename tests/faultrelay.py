"""A UDP relay on loopback that misbehaves on purpose, between a client and a lab, for tests.

    client --> relay.url --> [to_lab faults] --> lab
    client <-- relay.url <-- [to_client faults] <-- lab

Per direction, :class:`Faults` gives the probabilities of losing, duplicating, reordering and
delaying a datagram, drawn from a generator seeded with ``(seed, direction)``, a fixed number
of draws per datagram: the i-th datagram of a direction meets the same fate in every run.
Faults are bounded in count (datagram indices ``after <= i < until``, at most ``max_faults``
datagrams hit) and in time (``until_s`` s after ``start()``); :meth:`FaultRelay.disconnect`
drops everything, both ways, for ``duration_s`` s (or until :meth:`reconnect`).

What each fault does to datagram i of a direction:

* loss: dropped;
* duplicate: forwarded twice, the copy right after the original;
* reorder: held back (if duplicated, only the copy) and released just after the next datagram of
  that direction has been forwarded, or ``reorder_s`` s later if none comes;
* delay: forwarded (with its copy) ``delay_s`` s later; a delayed datagram is not also reordered.

For the security tests the relay is also the attacker on the path: ``capture=N`` keeps the last N
datagrams of each direction as they arrived (``relay.captured["to_lab"]``: a sniffer), and
:meth:`FaultRelay.inject` sends a datagram to the lab from the client's address as the lab sees it,
or to the client from the lab's (a sender that spoofs its source address).
"""

from __future__ import annotations

import collections
import heapq
import itertools
import random
import select
import socket
import threading
import time
from dataclasses import dataclass

from vbcs_mb.errors import LabLinkError
from vbcs_mb.hybrid.link.remote import SiteUrl, parse_site_url, resolve

__all__ = ["Faults", "FaultRelay"]


@dataclass(frozen=True)
class Faults:
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay: float = 0.0
    delay_s: float = 0.0
    reorder_s: float = 0.05  # s at most a reordered datagram waits for the next one
    after: int = 0  # first datagram index (0-based, per direction) that may be hit
    until: int | None = None  # ... and the first one that may not
    max_faults: int | None = None  # datagrams hit, at most
    until_s: float | None = None  # s after start() when faults stop

    def __post_init__(self):
        for name in ("loss", "duplicate", "reorder", "delay"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"Faults.{name} is a probability in [0, 1], not {getattr(self, name)}")
        if not 0.0 <= self.delay_s <= 5.0 or not 0.0 <= self.reorder_s <= 5.0:
            raise ValueError("Faults.delay_s and reorder_s are bounded to [0, 5] s")


_COUNTERS = ("datagrams", "forwarded", "lost", "duplicated", "reordered", "delayed", "disconnected")


class _Direction:
    def __init__(self, name, faults, seed):
        self.name, self.faults = name, faults or Faults()
        self.rng = random.Random(f"{seed}/{name}")
        self.i = 0
        self.hit = 0
        self.held = None  # (data, deadline)
        self.counts = dict.fromkeys(_COUNTERS, 0)


class FaultRelay:
    """Relay ``listen`` <-> ``target`` (the lab's udp:// address). One client at a time: replies go to
    the address the last client datagram came from. ``url``: where the client should send."""

    def __init__(self, target: str, *, to_lab: Faults | None = None, to_client: Faults | None = None,
                 seed: int = 0, listen: str = "udp://127.0.0.1:0", poll: float = 0.02, capture: int = 0):
        self.target = parse_site_url(target)
        self.listen = parse_site_url(listen)
        self.poll = poll
        self.dirs = {"to_lab": _Direction("to_lab", to_lab, seed), "to_client": _Direction("to_client", to_client,
                                                                                           seed)}
        self._client = None
        self.captured = {name: collections.deque(maxlen=capture) for name in self.dirs}
        self._timers = []  # heap of (due, n, direction, data)
        self._n = itertools.count()
        self._cut_until = None  # disconnected until (monotonic s); inf: until reconnect()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        self._front = self._back = None
        self.url = None

    # -- life cycle -----------------------------------------------------------------------------------------
    def start(self) -> "FaultRelay":
        family, addr = resolve(self.listen)
        target_family, self._target_addr = resolve(self.target)
        self._front = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._front.bind(addr)
        except OSError as e:
            self._front.close()
            raise LabLinkError(f"relay cannot listen on {self.listen}: {e.strerror or e}") from None
        self._back = socket.socket(target_family, socket.SOCK_DGRAM)
        host, port = self._front.getsockname()[:2]
        self.url = str(SiteUrl("udp", host, port))
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=f"fault relay {self.url}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        for s in (self._front, self._back):
            if s is not None:
                s.close()
        self._front = self._back = None

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def disconnect(self, duration_s: float | None = None) -> None:
        """Drop every datagram both ways for ``duration_s`` s (None: until :meth:`reconnect`)."""
        with self._lock:
            self._cut_until = time.monotonic() + duration_s if duration_s is not None else float("inf")

    def reconnect(self) -> None:
        with self._lock:
            self._cut_until = None

    def inject(self, direction: str, data: bytes) -> None:
        """Send ``data`` "to_lab" from the address the lab knows as the client's, or "to_client" from the one
        the client knows as the lab's: what an attacker who spoofs source addresses can do."""
        if direction == "to_lab":
            self._back.sendto(data, self._target_addr)
        elif self._client is not None:
            self._front.sendto(data, self._client)

    def stats(self) -> dict:
        """{"to_lab": {...}, "to_client": {...}}: datagrams in, forwarded (copies included), lost, duplicated,
        reordered, delayed, disconnected (dropped while cut)."""
        with self._lock:
            return {name: dict(d.counts) for name, d in self.dirs.items()}

    # -- the relay ------------------------------------------------------------------------------------------
    def _run(self) -> None:
        socks = [self._front, self._back]
        while not self._stop.is_set():
            now = time.monotonic()
            wake = now + self.poll
            with self._lock:
                if self._timers:
                    wake = min(wake, self._timers[0][0])
                for d in self.dirs.values():
                    if d.held is not None:
                        wake = min(wake, d.held[1])
            try:
                ready, _, _ = select.select(socks, [], [], max(0.0, wake - now))
            except (OSError, ValueError):
                return
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                except OSError:
                    continue
                if s is self._front:
                    self._client = addr
                    self._arrive(self.dirs["to_lab"], data)
                elif addr[:2] == self._target_addr[:2]:
                    self._arrive(self.dirs["to_client"], data)
            self._release_due()

    def _cut(self, now) -> bool:
        if self._cut_until is not None and now >= self._cut_until:
            self._cut_until = None
        return self._cut_until is not None

    def _arrive(self, d: _Direction, data: bytes) -> None:
        with self._lock:
            f, i, now = d.faults, d.i, time.monotonic()
            d.i += 1
            d.counts["datagrams"] += 1
            self.captured[d.name].append(data)
            u = [d.rng.random() for _ in range(4)]  # always 4 draws: the fate of datagram i depends on i only
            if self._cut(now):
                d.counts["disconnected"] += 1
                return
            eligible = (f.after <= i and (f.until is None or i < f.until)
                        and (f.max_faults is None or d.hit < f.max_faults)
                        and (f.until_s is None or now - self._t0 < f.until_s))
            lose = eligible and u[0] < f.loss
            dup = eligible and not lose and u[1] < f.duplicate
            delay = eligible and not lose and u[3] < f.delay
            hold = eligible and not lose and not delay and u[2] < f.reorder
            if lose or dup or delay or hold:
                d.hit += 1
            if lose:
                d.counts["lost"] += 1
                return
            copies = [data, data] if dup else [data]
            d.counts["duplicated"] += dup
            if delay:
                d.counts["delayed"] += 1
                for c in copies:
                    heapq.heappush(self._timers, (now + f.delay_s, next(self._n), d.name, c))
                return
            held = copies.pop() if hold else None
            for c in copies:
                self._emit(d, c)
            if d.held is not None and copies:  # overtaken by this datagram
                self._emit(d, d.held[0])
                d.held = None
            if held is not None:
                if d.held is not None:
                    self._emit(d, d.held[0])
                d.held = (held, now + f.reorder_s)
                d.counts["reordered"] += 1

    def _release_due(self) -> None:
        with self._lock:
            now = time.monotonic()
            while self._timers and self._timers[0][0] <= now:
                _, _, name, data = heapq.heappop(self._timers)
                self._emit(self.dirs[name], data)
            for d in self.dirs.values():
                if d.held is not None and d.held[1] <= now:
                    self._emit(d, d.held[0])
                    d.held = None

    def _emit(self, d: _Direction, data: bytes) -> None:
        try:
            if d.name == "to_lab":
                self._back.sendto(data, self._target_addr)
            elif self._client is not None:
                self._front.sendto(data, self._client)
            else:
                return
            d.counts["forwarded"] += 1
        except OSError:
            pass
