"""Exceptions with messages that help. The CLI turns them into one line and exit code 2."""


class VbcsError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class ScenarioError(VbcsError):
    """Bad scenario input: names the file, the key and what was expected."""

    def __init__(self, file, key, message):
        self.file, self.key, self.message = str(file), key, message
        where = f"{self.file}: {key}: " if key else f"{self.file}: "
        super().__init__(where + message)


class ModelError(VbcsError):
    """A vehicle description that cannot be built."""


class StabilityError(VbcsError):
    """A time step the chosen integrator cannot take."""


class ResourceError(ScenarioError):
    """A run too large for this machine (memory, disk) or above a limit that needs ``run.allow_large``."""


class DivergedError(StabilityError):
    """The solution left the physically possible range (non-finite, or a displacement beyond any
    elastic bridge or vehicle): the run stops at once. ``result``, when set by the run loop, holds
    the rows computed up to the last good step."""

    result = None


class RunFailed(VbcsError):
    """A run that started but could not finish; ``result`` holds what it computed (status failed)."""

    def __init__(self, message, result=None):
        super().__init__(message)
        self.result = result


class VbcsWarning(UserWarning):
    """A description that works but probably not as meant (the CLI prints each once, as ``vbcs: warning: ...``)."""


# ---- the errors of the hybrid test, the lab link, sweeps, recordings, verification and metrics: every
# user-facing exception lives here (the modules that raise them import them from here)


class HybridStopped(VbcsError):
    """The test stopped before its end (an interlock, the lab link, a signal); ``result`` holds
    everything up to there and the summary says why."""

    def __init__(self, message, result):
        super().__init__(message)
        self.result = result


class LoopRefused(VbcsError):
    """The loop check before a hybrid test: the compensated loop would grow more than
    ``hybrid.loop_limit`` allows over the crossing (:mod:`vbcs_mb.hybrid.loopcheck`); nothing was sent."""


class SweepError(VbcsError):
    """A sweep that cannot be set up: bad ``--values``, ``--param`` or options. One line."""


class OutputError(VbcsError):
    """A result file could not be written (a full disk, a file-size limit, a read-only folder): names the
    file and the cause; the file is left as it was before that write."""


class RecordingError(VbcsError):
    """A recording could not be written (its writer failed); the run's own results are not affected."""


class ProtocolError(VbcsError):
    """A datagram that is not a valid message of the link protocol (docs/protocol.md). ``reason``: "short", "magic", "version", "type",
    "length" or "auth"; ``version``: the datagram's version byte (when it could be read)."""

    def __init__(self, reason: str, message: str, version: int | None = None):
        self.reason, self.version = reason, version
        super().__init__(message)


class LabLinkError(VbcsError):
    """The remote lab cannot be reached, refused the session, or stopped answering."""


class KeyFileError(VbcsError):
    """A key file that is missing, too short, not hex or readable by others."""


class MetricError(VbcsError, ValueError):
    """A metric that cannot be computed from the given signals."""


class VerificationRefused(ScenarioError):
    """A run whose measured error is above ``run.tolerance`` (names the channel, the error and the step)."""
