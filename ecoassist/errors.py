"""The project's error types. Each message names the file (or key) and the problem, so the CLI can
print it as it is and exit non-zero."""

import errno


class EcoAssistError(Exception):
    """Base class: an error the user can act on; the CLI prints the message without a traceback."""


class FmuError(EcoAssistError):
    """An FMU that cannot be used: not a zip, unsafe member, wrong FMI version or type, bad binary."""


class SignalMapError(EcoAssistError):
    """A signal map that does not fit its FMU: missing variable, wrong causality, type or unit."""


class PlantError(EcoAssistError):
    """A plant call that failed at run time: a doStep that returned Error or Discard, NaN outputs."""


class ConfigError(EcoAssistError):
    """A configuration, scenario, cycle or campaign file that is malformed or out of range."""


class CheckpointError(EcoAssistError):
    """A checkpoint or policy file that cannot be used: unreadable, not ours, or made for another env
    or config; or a run whose saved state does not fit its checkpoint."""


class OutputError(EcoAssistError, OSError):
    """An artifact that cannot be written (read-only or full file system, no permission). Still an
    OSError (errno, filename) for callers that handle those; the message names the artifact."""

    @classmethod
    def of(cls, path: object, exc: OSError) -> "OutputError":
        # OSError's own arguments (errno, strerror, filename), so that it pickles across processes
        return cls(exc.errno, exc.strerror or str(exc), str(path))

    def __str__(self) -> str:
        return f"{self.filename}: cannot write: {self.strerror}{_HINTS.get(self.errno or 0, '')}"


_HINTS = {
    errno.ENOSPC: " (free some space, then rerun: the previous version, if any, is intact)",
    errno.EDQUOT: " (free some space, then rerun: the previous version, if any, is intact)",
    errno.EACCES: " (choose another output location, or make it writable)",
    errno.EPERM: " (choose another output location, or make it writable)",
    errno.EROFS: " (choose another output location on a writable file system)",
}
