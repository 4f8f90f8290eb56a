"""The FMU's own log, and FMI error statuses turned into errors that quote it.

Every failed FMI call, whether it went through FMPy (which raises FMICallException) or through
a raw ctypes call (which returns the status), reaches the user as one SimulationError naming
the FMU, the call, what was being done, the time and the FMU's last log messages.
"""

from __future__ import annotations

from fmpy.fmi1 import FMICallException

from cosim.errors import SimulationError

STATUS_NAMES = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class FmuLog:
    """The FMU's own log messages, kept so that an error can quote them."""

    def __init__(self) -> None:
        self.messages: list[str] = []

    def add(self, status: int, category: bytes | None, message: bytes | None) -> None:
        label = STATUS_NAMES[min(status, 5)]
        text = (message or b"").decode("utf-8", "replace")
        self.messages.append(f"[{label}] {text}")

    def tail(self, n: int = 5) -> str:
        return "\n".join(self.messages[-n:])

    def quoted(self) -> str:
        """The last messages as the end of an error message ("" if the FMU said nothing)."""
        tail = self.tail()
        return f"; the FMU said:\n{tail}" if tail else ""


def call_error(fmu_name: str, function: str, what: str, t_s: float,
               log: FmuLog) -> SimulationError:
    """The SimulationError for an FMI call that returned Error or Fatal."""
    return SimulationError(f"{fmu_name}: {function} returned an error during {what} at "
                           f"t = {t_s:.6g} s" + log.quoted(), t_s)


class FmiErrors:
    """Context manager: an FMICallException from FMPy becomes `call_error`'s SimulationError,
    at the plant's time when it is raised."""

    def __init__(self, plant, what: str) -> None:
        self.plant, self.what = plant, what

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None and issubclass(exc_type, FMICallException):
            p = self.plant
            raise call_error(p.path.name, exc.function, self.what, p.time_s, p.log) from exc
        return False
