"""The lock a result folder is written under, and signals held back for a few system calls.

:class:`Lock`: ``.NAME.vbcs-lock`` beside the folder NAME, ``flock``-ed for the whole write. The kernel
releases an flock when its process ends, however it ends (a SIGKILL, a crash), so a lock is never
stale: a leftover file is simply locked again by the next writer; the file says who holds it.

>>> import tempfile
>>> d = Path(tempfile.mkdtemp()) / "r"
>>> first = Lock(d).acquire()
>>> Lock(d).acquire()  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
vbcs_mb.errors.VbcsError: --out .../r: another vbcs is writing this result now (pid ...); wait for it to end, or choose another --out
>>> first.release(); Lock(d).acquire().release()
"""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

from .errors import VbcsError


class Lock:
    """An exclusive lock on writing ``dest``: ``.NAME.vbcs-lock`` beside it, flock-ed (the kernel releases it
    when the process ends, so a lock of a killed run is never stale), holding who has it."""

    def __init__(self, dest):
        self.dest = Path(dest)
        self.path = self.dest.with_name(f".{self.dest.name}.vbcs-lock")
        self.fd = None

    def acquire(self) -> Lock:
        import fcntl

        head = f"--out {self.dest}"
        for _ in range(100):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
            except OSError as e:
                raise VbcsError(f"{head}: cannot write in {self.path.parent}: {e.strerror or e}") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read(fd)
                os.close(fd)
                raise VbcsError(f"{head}: another vbcs is writing this result now ({holder}); wait for it to end, "
                                f"or choose another --out") from None
            try:  # the file may have been unlinked by the holder that just let go: then lock the new one
                same = os.fstat(fd).st_ino == os.stat(self.path, follow_symlinks=False).st_ino
            except OSError:
                same = False
            if same:
                break
            os.close(fd)
        else:
            raise VbcsError(f"{head}: cannot take the lock {self.path}")
        info = f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%H:%M:%S')}: " \
               f"{' '.join(['vbcs'] + sys.argv[1:])[:200]}"
        try:
            os.ftruncate(fd, 0)
            os.write(fd, info.encode("utf-8", "replace"))
        except OSError:  # a full disk: the lock holds all the same
            pass
        self.fd = fd
        return self

    def release(self) -> None:
        if self.fd is not None:
            try:
                os.unlink(self.path)
            except OSError:
                pass
            os.close(self.fd)
            self.fd = None


def _read(fd) -> str:
    try:
        return os.pread(fd, 400, 0).decode("utf-8", "replace").strip() or "its pid is not recorded"
    except OSError:
        return "its pid is not recorded"


class signals_held:
    """SIGINT and SIGTERM held back while a few system calls must not be split (a result moved into place),
    then handled as they would have been. Their Python handlers are swapped for ones that only note them
    (in the main thread: where Python runs every signal handler, whichever thread the kernel chose; a
    thread mask would not do, since the kernel may deliver a process's signal to any of its threads)."""

    def __enter__(self):
        import signal
        import threading

        self.caught, self.old = [], {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self.old[s] = signal.signal(s, lambda signum, frame: self.caught.append(signum))
        return self

    def __exit__(self, *exc):
        import signal

        for s, handler in self.old.items():
            signal.signal(s, handler)
        for signum in self.caught:  # as if they came now
            handler = self.old[signum]
            if callable(handler):
                handler(signum, None)
            elif handler == signal.SIG_DFL:
                os.kill(os.getpid(), signum)
        return False
