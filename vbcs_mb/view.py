"""``vbcs view FILE.rrd``: open a recording in rerun's native viewer, or in its bundled web viewer.

With a display (macOS, Windows, or ``DISPLAY`` / ``WAYLAND_DISPLAY`` set) the native viewer
opens; without one (a server, a container, ssh) the bundled web viewer is served on
127.0.0.1 and its address printed::

    $ vbcs view results/case1/case1.rrd
    serving results/case1/case1.rrd with rerun's web viewer; open
      http://127.0.0.1:9090/?url=rerun%2Bhttp://127.0.0.1:9876/proxy
    (Ctrl-C to stop)

Over ssh, forward both ports (``ssh -L 9090:127.0.0.1:9090 -L 9876:127.0.0.1:9876 host``).
Both ways run rerun's own executable (shipped with rerun-sdk) as a child process; Ctrl-C,
SIGTERM or SIGHUP stop it (no server is left holding the ports) and return 0.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from .errors import VbcsError


def has_display() -> bool:
    """True where a native window can open: macOS, Windows, or an X11 / Wayland display."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> Path:
    """The ``rerun`` binary bundled with rerun-sdk (not the Python wrapper, which leaves it running when stopped)."""
    if os.environ.get("RERUN_CLI_PATH"):
        return Path(os.environ["RERUN_CLI_PATH"])
    try:
        import rerun_cli
    except ImportError:
        raise VbcsError("rerun-sdk is not installed (pip install rerun-sdk)") from None
    exe = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform == "win32" else "rerun")
    if not exe.exists():
        raise VbcsError(f"rerun's viewer executable is missing from the rerun-sdk install: {exe}")
    return exe


def web_url(web_port: int, grpc_port: int, host="127.0.0.1", history_port=None) -> str:
    """The web viewer's address for a gRPC stream (and, for a live view, the history served before it)."""
    first = f"url=http://{host}:{history_port}/history.rrd&" if history_port else ""
    return f"http://{host}:{web_port}/?{first}url=rerun%2Bhttp://{host}:{grpc_port}/proxy"


def free_port(host="127.0.0.1") -> int:
    """A TCP port free right now (for tests and screenshots)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def _port_free(port: int, host="127.0.0.1") -> bool:
    with socket.socket() as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
        return True


def _check(path) -> Path:
    path = Path(path)
    if not path.is_file():
        raise VbcsError(f"no recording at {path}")
    return path


def serve(path, web_port=9090, grpc_port=9876, timeout=60.0) -> tuple[subprocess.Popen, str]:
    """Start rerun's web viewer for ``path`` on 127.0.0.1; return (process, address) once it answers.

    The caller stops the process (``terminate()``). Raises VbcsError if a port is taken
    or the server does not come up within ``timeout`` s.
    """
    path = _check(path)
    for name, port in (("web", web_port), ("gRPC", grpc_port)):
        if not _port_free(port):
            raise VbcsError(f"port {port} ({name}) is in use; choose another with --{name.lower()}-port")
    cmd = [str(rerun_executable()), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
           "--port", str(grpc_port), str(path)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    end = time.monotonic() + timeout
    try:
        while True:
            if proc.poll() is not None:
                err = proc.stderr.read().decode(errors="replace").strip().splitlines()
                raise VbcsError(f"rerun's web viewer exited at once: {err[-1] if err else proc.returncode}")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2):
                    break
            except OSError:
                if time.monotonic() > end:
                    raise VbcsError(f"rerun's web viewer did not answer on port {web_port} within {timeout:g} s") \
                        from None
                time.sleep(0.2)
    except BaseException:  # an error, Ctrl-C or a signal while starting: do not leave the server running
        stop(proc)
        raise
    return proc, web_url(web_port, grpc_port)


def stop(proc: subprocess.Popen, grace=5.0) -> None:
    """Terminate a viewer process we started, then kill it if it lingers."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(grace)


def view(path, web_port=9090, grpc_port=9876, open_browser=None, web=None, out=sys.stdout) -> int:
    """Show a recording until the viewer is closed or Ctrl-C; return an exit code.

    ``web``: None picks the native viewer if :func:`has_display`, else the web viewer;
    ``open_browser``: None opens a browser only when there is a display.
    """
    path = _check(path)
    display = has_display()
    use_web = (not display) if web is None else web
    if open_browser is None:
        open_browser = display
    proc = None
    try:
        with _signals_stop():  # before the child exists: a signal at any moment stops it
            if not use_web:
                proc = subprocess.Popen([str(rerun_executable()), str(path)])
                print(f"opened {path} in rerun's viewer (close its window or Ctrl-C to stop)", file=out)
            else:
                proc, url = serve(path, web_port, grpc_port)
                print(f"serving {path} with rerun's web viewer; open\n  {url}\n(Ctrl-C to stop)", file=out, flush=True)
                if open_browser:
                    import webbrowser

                    webbrowser.open(url)
            code = proc.wait()
    except (KeyboardInterrupt, _Stop) as e:
        print(f"viewer stopped{f' ({e})' if str(e) else ''}", file=out)
        return 0
    finally:
        if proc is not None:
            stop(proc)  # never leave the server child behind, whatever ends the wait
    return 0 if code in (0, -2, 130) else 1


class _Stop(Exception):
    """SIGTERM or SIGHUP while serving: stop the viewer child and return."""


class _signals_stop:
    """Turn SIGTERM and SIGHUP into :class:`_Stop` in the main thread (restored afterwards)."""

    def __enter__(self):
        import signal
        import threading

        self.old = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
                if sig is not None:
                    self.old[sig] = signal.signal(sig, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        import signal

        raise _Stop(signal.Signals(signum).name)

    def __exit__(self, *exc):
        import signal

        for sig, handler in self.old.items():
            signal.signal(sig, handler)
