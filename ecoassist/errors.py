"""The project's error types. Each message names the file (or key) and the problem, so the CLI can
print it as it is and exit non-zero."""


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
