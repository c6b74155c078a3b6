"""Rate limits of the lab: HELLOs verified per second (:class:`TokenBucket`) and console lines
(:class:`Console`), so a flood of datagrams can neither burn the lab's CPU on HMACs nor bury its
console (a replay of an ended session's TRIALs once printed 99 000 lines in one test).

>>> lines = []
>>> con = Console(lines.append)
>>> for i in range(5):
...     con.note("busy", f"ERROR {i}", now=0.1 * i, every=1.0)
>>> con.note("busy", "ERROR 5", now=1.2, every=1.0)
>>> lines
['ERROR 0', 'ERROR 5 (and 4 more like it not shown)']
"""

from __future__ import annotations

import time


class TokenBucket:
    """At most ``rate`` events per second on average, ``burst`` at once."""

    def __init__(self, rate: float, burst: float):
        self.rate, self.burst, self.tokens, self.t = float(rate), float(burst), float(burst), time.monotonic()

    def take(self, now: float) -> bool:
        self.tokens = min(self.burst, self.tokens + (now - self.t) * self.rate)
        self.t = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True


class Console:
    """``log(line)``, with :meth:`note`: at most one line of a kind per ``every`` s, the next one
    saying how many were left out."""

    def __init__(self, log):
        self.log, self._noted, self._quiet = log, {}, {}

    def __call__(self, line: str) -> None:
        self.log(line)

    def note(self, kind: str, line: str, now: float | None = None, every: float = 5.0) -> None:
        now = time.monotonic() if now is None else now
        if now - self._noted.get(kind, -1e9) >= every:
            quiet = self._quiet.pop(kind, 0)
            self._noted[kind] = now
            self.log(line + (f" (and {quiet} more like it not shown)" if quiet else ""))
        else:
            self._quiet[kind] = self._quiet.get(kind, 0) + 1
