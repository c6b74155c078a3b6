"""Result folders: vbcs writes only into folders of its own and removes only what it wrote.

A result folder carries a marker, ``.vbcs-result`` (JSON: the vbcs version, the command, the kind
of result, when, and the list of files vbcs wrote there). The rules, for every command that writes
(``run``, ``hybrid``, ``crosscheck``, a sweep's runs, ``Result.write``; sweeps and envelopes through
:func:`sweep_folder`):

* ``--out`` must name a folder of its own: not ``.``, ``..``, ``/``, the current folder or one above
  it, not a symbolic link, not a file;
* an existing ``--out`` is replaced only if it is empty or a vbcs result holding nothing but the
  files its marker lists: a folder without a marker (``results/``, ``~/thesis``) or with files vbcs did
  not write is refused before anything runs, and nothing in it is touched;
* while it writes, vbcs holds a lock beside the folder (``.NAME.vbcs-lock``: an ``flock``, released by
  the kernel when the process ends however it ends; the file says which process holds it), so a
  second writer to the same ``--out`` is refused in one line;
* the new result is written into a fresh scratch folder beside it (``NAME.vbcs-partial-XXXXXXXX``,
  made exclusively: never an existing path) and moved into place when its ``summary.json`` is there;
  the earlier result is first moved into a fresh hidden folder, then only the files its marker lists
  are removed. A run killed before its summary leaves its scratch folder (the rows so far, no
  summary) and the earlier result untouched.

>>> import tempfile
>>> root = Path(tempfile.mkdtemp())
>>> with ResultFolder(root / "r") as tmp:
...     _ = (tmp / "summary.json").write_text("{}")
>>> sorted(p.name for p in (root / "r").iterdir())
['.vbcs-result', 'summary.json']
>>> (root / "mine").mkdir(); _ = (root / "mine" / "thesis.tex").write_text("...")
>>> ResultFolder(root / "mine")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
vbcs_mb.errors.VbcsError: --out .../mine: the folder exists and is not a vbcs result (no .vbcs-result in it): vbcs only replaces what it wrote; choose a new folder, or empty this one
"""

from __future__ import annotations

import glob
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from . import __version__
from .errors import VbcsError
from .lockfile import Lock, signals_held

MARKER = ".vbcs-result"
PARTIAL = ".vbcs-partial-"  # scratch folders: NAME.vbcs-partial-XXXXXXXX
SWEEP_KINDS = ("sweep", "envelope", "tables")  # folders that hold many runs, written in place (never replaced whole)


def shown(dest: Path) -> str:
    """``dest`` as the user gave it, for a message."""
    return str(dest)


def check_destination(dest, kind: str = "run") -> dict | None:
    """Refuse (VbcsError, one line) an ``--out`` that vbcs must not write into; returns the marker of an
    earlier result there (None: nothing there, or an empty folder)."""
    dest = Path(dest)
    head = f"--out {shown(dest)}"
    try:
        here, full = Path.cwd().resolve(), dest.resolve()
    except OSError as e:
        raise VbcsError(f"{head}: cannot resolve the path: {e.strerror or e}") from None
    if dest.name in ("", ".", "..") or full == full.parent or full == here or full in here.parents:
        raise VbcsError(f"{head}: expected a folder of its own for the result (a new name, or an earlier vbcs "
                        f"result), not the current folder, one above it or /")
    if dest.is_symlink():
        raise VbcsError(f"{head}: is a symbolic link (to {os.readlink(dest)}): give the folder itself")
    if dest.exists() and not dest.is_dir():
        raise VbcsError(f"{head}: expected a folder, but it is an existing file")
    if dest.parent.exists() and not dest.parent.is_dir():
        raise VbcsError(f"{head}: expected a folder, but {dest.parent} is a file")
    if not dest.is_dir():
        return None
    try:
        entries = os.listdir(dest)
    except OSError as e:
        raise VbcsError(f"{head}: cannot read the folder: {e.strerror or e}") from None
    if not entries:
        return None
    marker = read_marker(dest)
    if marker is None:
        raise VbcsError(f"{head}: the folder exists and is not a vbcs result (no {MARKER} in it): vbcs only "
                        f"replaces what it wrote; choose a new folder, or empty this one")
    theirs, ours = marker.get("kind") in SWEEP_KINDS, kind in SWEEP_KINDS
    if theirs != ours:
        raise VbcsError(f"{head}: holds a vbcs {marker.get('kind')} ({marker.get('command', '?')}), not a "
                        f"{kind}'s result: choose another --out")
    if not ours:
        extra = foreign_files(dest, marker)
        if extra:
            more = f" and {len(extra) - 3} more" if len(extra) > 3 else ""
            raise VbcsError(f"{head}: holds files vbcs did not write ({', '.join(extra[:3])}{more}): move them "
                            f"out first, or choose another --out (vbcs never deletes what it did not write)")
    return marker


def read_marker(folder) -> dict | None:
    """The marker of a vbcs result folder, or None (no marker, or not one vbcs wrote). A result of a vbcs
    before markers (a ``summary.json`` with its ``scenario_sha256`` and nothing but files of the names
    vbcs writes, :data:`LEGACY`) counts as marked, listing those files."""
    p = Path(folder) / MARKER
    try:
        if p.is_symlink() or not p.is_file() or p.stat().st_size > 1 << 24:
            return _legacy(folder)
        m = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return m if isinstance(m, dict) and m.get("vbcs") and isinstance(m.get("files", []), list) else None


#: the files a result folder of an earlier vbcs holds (at its top, or one folder down: reference/, an engine's)
LEGACY = {"summary.json", "timeseries.csv", "commands.csv", "report.md", "overlay.png", "point.json", "error.txt"}


def _legacy(folder) -> dict | None:
    folder = Path(folder)
    try:
        summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
        files = listing(folder)
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    ours = isinstance(summary, dict) and "scenario_sha256" in summary and "versions" in summary
    if ours and all(Path(f).name in LEGACY and len(Path(f).parts) <= 2 for f in files):
        return {"vbcs": "before markers", "kind": "run", "files": files}
    return None


def listing(folder) -> list:
    """Every entry below ``folder`` that is not a folder, as POSIX paths relative to it (the marker left out),
    symbolic links included (never followed)."""
    folder, out = Path(folder), []
    for root, dirs, files in os.walk(folder, followlinks=False):
        rel = Path(root).relative_to(folder)
        out += [(rel / f).as_posix() for f in files]
        out += [(rel / d).as_posix() for d in dirs if (Path(root) / d).is_symlink()]
    return sorted(p for p in out if p != MARKER)


def foreign_files(folder, marker) -> list:
    """The files in ``folder`` that its marker does not list (someone else's)."""
    ours = set(marker.get("files", []))
    return [p for p in listing(folder) if p not in ours]


def write_marker(folder, kind: str, files=None, **extra) -> None:
    """Write (atomically) ``folder``'s marker: kind, command, version, pid, time and the files vbcs wrote."""
    folder = Path(folder)
    m = {"vbcs": __version__, "kind": kind, "command": " ".join(["vbcs"] + sys.argv[1:])[:2000],
         "pid": os.getpid(), "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
         "files": sorted(files if files is not None else listing(folder)), **extra}
    tmp = folder / (MARKER + ".tmp")
    tmp.write_text(json.dumps(m, indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, folder / MARKER)


def update_marker(folder, added=(), removed=()) -> None:
    """Add files vbcs wrote into a result folder after it was made (a sweep run's point.json), or drop
    ones it removed; a folder without a marker gets one (kind run)."""
    m = read_marker(folder) or {"kind": "run", "files": []}
    files = (set(m.get("files", [])) | set(added)) - set(removed)
    write_marker(folder, m.get("kind", "run"), files, **{k: v for k, v in m.items()
                                                          if k not in ("vbcs", "kind", "command", "pid", "written",
                                                                       "files")})


def write_into(folder, name: str, text: str, kind: str = "run") -> Path:
    """Write file ``name`` into the vbcs folder ``folder`` (made, with its marker, if absent), atomically,
    and list it in the marker."""
    folder = Path(folder)
    if folder.exists() and read_marker(folder) is None and any(folder.iterdir()):
        raise VbcsError(f"{folder}: not a vbcs result folder: {name} not written")
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{name}.tmp"
    tmp.write_text(text)
    os.replace(tmp, folder / name)
    if read_marker(folder) is None:
        write_marker(folder, kind, [name])
    else:
        update_marker(folder, added=[name])
    return folder / name


def remove_from(folder, name: str) -> None:
    """Remove file ``name`` vbcs wrote into ``folder`` (and drop it from the marker)."""
    folder = Path(folder)
    if read_marker(folder) is None:
        return
    (folder / name).unlink(missing_ok=True)
    update_marker(folder, removed=[name])


def remove_result(folder) -> list:
    """Remove a vbcs result folder: the files its marker lists, then its empty folders and the marker.
    Returns what was left because vbcs did not write it (then the folder stays)."""
    folder = Path(folder)
    marker = read_marker(folder) or {"files": []}
    for rel in marker.get("files", []):
        p = folder / rel
        if ".." not in Path(rel).parts and (p.is_file() or p.is_symlink()):
            p.unlink()
    for root, dirs, _ in sorted(os.walk(folder), key=lambda w: -len(Path(w[0]).parts)):
        for d in dirs:
            try:
                (Path(root) / d).rmdir()
            except OSError:
                pass
    left = listing(folder)
    if not left:
        (folder / MARKER).unlink(missing_ok=True)
        try:
            folder.rmdir()
        except OSError:
            left = sorted(os.listdir(folder))
    return left


def final_name(path) -> Path:
    """The result folder a scratch folder becomes: ``NAME.vbcs-partial-XXXX`` -> ``NAME``."""
    path = Path(path)
    head, sep, _ = path.name.rpartition(PARTIAL)
    return path.with_name(head) if sep else path


class ResultFolder:
    """Write a result into a scratch folder beside ``dest`` and move it to ``dest`` when its summary is
    there (the rules: the module's docstring).

    ``with ResultFolder(dest) as tmp:`` checks ``dest`` (here, refusing at once what must not be
    written), takes the lock and yields the scratch folder. On leaving the block, with or without an
    exception, a scratch folder with a ``summary.json`` replaces ``dest`` (``notice(line)`` is told when
    an earlier result was replaced); an empty one is removed; one with data but no summary (a crash
    before the summary) stays, and ``dest`` is untouched. So ``dest`` holds either the previous complete
    result or this one, never a mixture, and nothing vbcs did not write is ever removed.
    """

    def __init__(self, dest, kind: str = "run", notice=None):
        self.dest, self.kind, self.notice = Path(dest), kind, notice
        check_destination(self.dest, kind)
        self.partial = self.lock = None

    def __enter__(self) -> Path:
        self.lock = Lock(self.dest)
        parent = self.dest.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise VbcsError(f"--out {shown(self.dest)}: cannot make the folder {parent}: {e.strerror or e}") from None
        self.lock.acquire()
        try:
            check_destination(self.dest, self.kind)  # again, under the lock
            if self.notice:  # no other vbcs writes this result now: those are runs that were stopped
                for old in sorted(parent.glob(glob.escape(self.dest.name) + PARTIAL + "*")):
                    self.notice(f"{old} holds an earlier run of {shown(self.dest)} that stopped before its summary "
                                f"(kept; remove it once you are done with it)")
            self.partial = Path(tempfile.mkdtemp(prefix=self.dest.name + PARTIAL, dir=parent))
            os.chmod(self.partial, 0o755)
            write_marker(self.partial, self.kind, [])
        except BaseException as e:
            if self.partial is not None:  # made, but its marker could not be written: leave nothing behind
                (self.partial / (MARKER + ".tmp")).unlink(missing_ok=True)
                (self.partial / MARKER).unlink(missing_ok=True)
                _rmdir(self.partial)
            self.lock.release()
            if isinstance(e, OSError):
                raise VbcsError(f"--out {shown(self.dest)}: cannot write in {parent}: {e.strerror or e}") from None
            raise
        return self.partial

    def __exit__(self, exc_type, exc, tb):
        try:
            if (self.partial / "summary.json").is_file():
                self.commit()
            elif not listing(self.partial):
                (self.partial / MARKER).unlink(missing_ok=True)
                self.partial.rmdir()  # nothing was computed (e.g. the engine could not be built)
            elif isinstance(exc, VbcsError) and exc.args and str(self.partial) not in str(exc):
                exc.args = (f"{exc.args[0]}; what was written is in {self.partial} (no summary)",) + exc.args[1:]
        finally:
            self.lock.release()
        return False

    def commit(self) -> None:
        """Move the scratch folder into place: the earlier result aside, this one in, the earlier one's files
        removed; SIGINT and SIGTERM held back meanwhile (a Ctrl-C at that moment must not leave DEST without
        a whole result, nor a hidden earlier one behind)."""
        dest, tomb, left = self.dest, None, []
        with signals_held():
            try:
                write_marker(self.partial, self.kind)
                replaced = check_destination(dest, self.kind) is not None  # still ours to replace (under the lock)
                if dest.is_dir():
                    tomb = Path(tempfile.mkdtemp(prefix=f".{dest.name}.vbcs-old-", dir=dest.parent))
                    os.rename(dest, tomb / dest.name)
                try:
                    os.rename(self.partial, dest)
                except OSError:
                    if tomb is not None:  # put the earlier result back where it was
                        os.rename(tomb / dest.name, dest)
                        _rmdir(tomb)
                        tomb = None
                    raise
            except (OSError, VbcsError) as e:
                why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
                raise VbcsError(f"--out {shown(dest)}: cannot move the result into place ({why}); it is complete "
                                f"in {self.partial}" + (f", the earlier one in {tomb / dest.name}" if tomb else "")
                                ) from None
            if tomb is not None:
                try:
                    left = remove_result(tomb / dest.name)
                except OSError as e:
                    left = [f"(cannot remove it: {e.strerror or e})"]
                if not left:
                    _rmdir(tomb)
        if left and self.notice:
            self.notice(f"kept {len(left)} files vbcs did not write from the earlier result in {tomb}")
        if replaced and self.notice:
            self.notice(f"replaced the earlier result in {shown(dest)}/")


def _rmdir(path) -> None:
    try:
        Path(path).rmdir()
    except OSError:
        pass


def sweep_folder(out, kind: str = "sweep") -> Lock:
    """Check and lock a sweep's (or an envelope's) ``out`` for writing in place (resumed runs are reused):
    refuses what :func:`check_destination` refuses and a folder another vbcs is writing; marks it. Returns
    the lock (release it when the sweep ends)."""
    out = Path(out)
    check_destination(out, kind)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise VbcsError(f"--out {shown(out)}: cannot make the folder: {e.strerror or e}") from None
    lock = Lock(out).acquire()
    try:
        check_destination(out, kind)
        if read_marker(out) is None:
            write_marker(out, kind, [])
    except OSError as e:
        lock.release()
        raise VbcsError(f"--out {shown(out)}: cannot write in it: {e.strerror or e}") from None
    except BaseException:
        lock.release()
        raise
    return lock
