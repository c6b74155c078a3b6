"""A ring of rows in shared memory: how the test's loop hands its rows to the live view without waiting."""

from __future__ import annotations


class Ring:
    """Rows of floats in shared memory: one writer (the loop), one reader (the live process).

    ``put`` writes the row, then the count (x86 and ARM64 keep this order for a reader that reads
    the count first); ``read`` copies what is new and drops what was overwritten meanwhile.
    """

    def __init__(self, width: int, capacity: int, name: str | None = None):
        import numpy as np
        from multiprocessing import shared_memory

        self.width, self.capacity = int(width), max(2, int(capacity))
        size = 8 * (2 + self.capacity * self.width)
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=size)
        self.owner = name is None
        self.head = np.ndarray((2,), dtype=np.int64, buffer=self.shm.buf)  # rows written, (unused)
        self.data = np.ndarray((self.capacity, self.width), dtype=np.float64, buffer=self.shm.buf, offset=16)
        if self.owner:
            self.head[:] = 0
        self.seen = 0  # reader side: rows consumed
        self.dropped = 0

    @property
    def name(self) -> str:
        return self.shm.name

    def put(self, row) -> None:
        n = int(self.head[0])
        self.data[n % self.capacity] = row
        self.head[0] = n + 1

    def read(self):
        """(rows new since the last read, in order; rows lost to overwriting this time)."""
        import numpy as np

        n = int(self.head[0])
        first = max(self.seen, n - self.capacity + 1)  # keep one slot of margin against the writer
        idx = np.arange(first, n) % self.capacity
        rows = self.data[idx].copy()
        after = int(self.head[0])
        torn = max(0, after - self.capacity + 1 - first)  # overwritten while copying
        lost = first - self.seen + torn
        self.seen, self.dropped = n, self.dropped + lost
        return rows[torn:], lost

    def close(self) -> None:
        self.head = self.data = None
        self.shm.close()
        if self.owner:
            self.shm.unlink()
