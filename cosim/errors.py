"""Errors a user can cause, each with a message that names the thing and the fix.

The CLI prints `str(error)` for these and exits non-zero; anything else is a bug.
"""


class CosimError(Exception):
    """Base of every error the user can cause or fix."""


class ConfigError(CosimError):
    """A bad option or configuration value."""


class PlantError(CosimError):
    """The plant FMU cannot be used: unreadable, incompatible, or missing a variable."""


class SimulationError(CosimError):
    """The plant failed during a run (an FMI error status, contact with the rail, NaN).

    The master stops the run there and keeps every row reached.
    """

    def __init__(self, message: str, time_s: float | None = None):
        super().__init__(message)
        self.time_s = time_s


class PlantCrashed(SimulationError):
    """An isolated plant's process died (segfault, abort) during an FMI call."""


class PlantTimeout(SimulationError):
    """An isolated plant did not answer an FMI call within its timeout."""


class OutputError(CosimError):
    """A result file could not be written (disk full, file-size limit, permission).

    Raised after every file that could be written has been, with a summary.json saying which
    ones are missing and why; `written` lists the files that are there.
    """

    def __init__(self, message: str, written: list | None = None):
        super().__init__(message)
        self.written = written or []
