"""A plant FMU in its own process: a segfault, abort or hang in the FMU stops the run, not
the master.

`IsolatedPlant` has the interface of `FmuPlant` and runs one in a child process (multiprocessing,
spawn). The two talk through a pipe: per step one request of packed doubles (t, h, inputs) and
one reply of packed doubles (outputs); only the rare calls (start, errors) carry JSON. Nothing
from the child is unpickled, so even an FMU that scribbles on the pipe cannot run code in the
master. The child appends the FMU's log messages to a file, flushed per line, so the last ones
survive a crash and are quoted in the error.

| failure in the child                      | raised in the master                       |
|-------------------------------------------|--------------------------------------------|
| a `CosimError` (FMI error status, bad FMU) | the same type with the same message        |
| the process dies (signal, exit)            | `PlantCrashed`: FMU, FMI call, time, signal |
| no answer within `timeout_s`               | `PlantTimeout`: FMU, FMI call, time; killed |
| any other exception (a bug)                | `RuntimeError` with the child's traceback   |
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import struct
import tempfile
import traceback
import weakref
from multiprocessing.connection import Connection, wait
from pathlib import Path

import numpy as np

from cosim import errors
from cosim.errors import CosimError, PlantCrashed, PlantTimeout
from cosim.plant.adapter import INTERFACES, FmuLog
from cosim.plant.model_exchange import EVENT_TOL_S
from cosim.plant.roles import PlantInterface

DEFAULT_TIMEOUT_S = 10.0
STARTUP_TIMEOUT_S = 120.0  # a fresh interpreter importing numpy and FMPy, on a busy machine

# requests: one opcode byte, then the payload; replies: b"K" (ok) + payload, or b"E" + JSON
_LOAD, _START, _STEP, _OUTPUTS, _RESET, _CLOSE = b"L", b"S", b"D", b"Y", b"R", b"C"
_OK, _ERR, _READY = b"K", b"E", b"H"
_ERROR_TYPES = {cls.__name__: cls for cls in vars(errors).values()
                if isinstance(cls, type) and issubclass(cls, CosimError)}


class IsolatedPlant:
    """An `FmuPlant` in a child process; `start` then `step` repeatedly, then `close`.

    timeout_s: the longest any one call (loading, start, a step, ...) may take before the
    child is taken to hang, killed, and `PlantTimeout` raised.
    """

    def __init__(
        self,
        fmu_path: str | os.PathLike,
        interface: PlantInterface,
        kind: str = "cs",
        rtol: float = 1e-10,
        instance_name: str = "plant",
        timeout_s: float = DEFAULT_TIMEOUT_S,
        event_tol_s: float = EVENT_TOL_S,
        integrator: str = "dopri5",
    ) -> None:
        self.path = Path(fmu_path)
        self.interface = interface
        self.kind = kind
        self.rtol = rtol
        self.event_tol_s = event_tol_s
        self.integrator = integrator
        self.timeout_s = timeout_s
        self.time_s = float("nan")
        self._stopped: str | None = None  # why the child is gone, once it is
        self._prefix = "fmi"
        n_in = len(interface.inputs())
        self._step_request = struct.Struct(f"<c{2 + n_in}d")
        self._request_buffer = bytearray(self._step_request.size)
        fd, log_path = tempfile.mkstemp(prefix="maglev-plant-", suffix=".log")
        os.close(fd)
        self._log_path = Path(log_path)

        ctx = multiprocessing.get_context("spawn")
        self._conn, child_end = ctx.Pipe(duplex=True)
        self._process = ctx.Process(
            target=_serve, name=f"plant {self.path.name}", daemon=True,
            args=(child_end, str(self.path), interface, kind, rtol, instance_name, log_path,
                  event_tol_s, integrator))
        self._process.start()
        child_end.close()  # so that the child's death reads as end-of-file here
        self._finalizer = weakref.finalize(self, _stop, self._process, self._conn,
                                           self._log_path)
        try:
            self._wait_until_ready()
            reply = self._call(_LOAD, b"", "loading (extract, load the library, Instantiate)")
        except BaseException:
            self._stopped = "failed to load"
            self._finalizer()  # end the child now, not whenever this object is collected
            raise
        self._prefix = "fmi" + json.loads(reply)["fmi_version"][0]

    # -- the FmuPlant interface ----------------------------------------------------------------

    def start(self, start_s: float, inputs_si: np.ndarray,
              parameters: dict[str, float] | None = None) -> np.ndarray:
        """Initialise at start_s with the given inputs; returns the SI outputs there."""
        self.time_s = start_s
        payload = json.dumps({"start_s": start_s, "inputs": np.asarray(inputs_si).tolist(),
                              "parameters": parameters}).encode()
        p = self._prefix
        reply = self._call(_START, payload, f"initialisation ({p}EnterInitializationMode, "
                           f"{p}ExitInitializationMode)")
        return np.frombuffer(reply, dtype="<f8").copy()

    def step(self, t_s: float, step_s: float, inputs_si: np.ndarray) -> np.ndarray:
        """Hold inputs over [t, t + h], advance, and return the SI outputs at t + h."""
        self.time_s = t_s
        self._step_request.pack_into(self._request_buffer, 0, _STEP, t_s, step_s, *inputs_si)
        call = (f"step ({self._prefix}DoStep)" if self.kind == "cs" else
                f"step (Model Exchange integration, {self._prefix}GetDerivatives)")
        reply = self._call(None, self._request_buffer, call)
        self.time_s = t_s + step_s
        return np.frombuffer(reply, dtype="<f8").copy()

    def outputs(self) -> np.ndarray:
        reply = self._call(_OUTPUTS, b"", f"reading outputs ({self._prefix}GetReal)")
        return np.frombuffer(reply, dtype="<f8").copy()

    def reset(self) -> None:
        """Back to the instantiated state (fmiReset), ready for another `start`."""
        self._call(_RESET, b"", f"reset ({self._prefix}Reset)")

    @property
    def log(self) -> FmuLog:
        """The FMU's log messages so far (read from the file the child writes)."""
        log = FmuLog()
        log.messages = self._log_lines()
        return log

    @property
    def pid(self) -> int | None:
        return self._process.pid

    @property
    def alive(self) -> bool:
        return self._process.is_alive()

    def close(self) -> None:
        """Terminate and free the FMU, then end the child (killed if it does not answer)."""
        if self._stopped is None:
            try:
                self._call(_CLOSE, b"", f"close ({self._prefix}Terminate, "
                           f"{self._prefix}FreeInstance)")
            except CosimError:
                pass  # closing a broken FMU: the child is gone or killed either way
            self._stopped = "closed"
        self._finalizer()

    def __enter__(self) -> IsolatedPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the channel ------------------------------------------------------------------------

    def _call(self, op: bytes | None, payload: bytes | bytearray, what: str) -> bytes:
        name = self.path.name
        if self._stopped is not None:
            raise PlantCrashed(f"{name}: the plant process is no longer running "
                               f"({self._stopped}); open the plant again")
        try:
            self._conn.send_bytes(payload if op is None else op + payload)
            # poll on the pipe alone: the child's death closes its end, which reads as
            # end-of-file here (a selector over pipe and sentinel cost ~20 µs per call)
            ready = self._conn.poll(self.timeout_s)
            if not ready:
                self._kill()
                self._stopped = f"killed after {what} hung"
                raise self._error(PlantTimeout, (
                    f"{name}: no answer from {what}{self._at()} within "
                    f"{self.timeout_s:g} s; the plant process was killed (raise the timeout "
                    "if the FMU is only slow)"))
            reply = self._conn.recv_bytes()
        except (EOFError, BrokenPipeError, ConnectionResetError):
            self._process.join(1.0)
            how = _describe_exit(self._process.exitcode)
            self._stopped = how
            raise self._error(PlantCrashed, (
                f"{name}: the plant process {how} during {what}{self._at()}; "
                "the master is unaffected")) from None
        if reply[:1] == _OK:
            return reply[1:]
        raise _rebuild_error(reply[1:], name)

    def _wait_until_ready(self) -> None:
        """The interpreter's start-up is not the FMU's: it is not charged to timeout_s."""
        if wait([self._conn, self._process.sentinel], STARTUP_TIMEOUT_S):
            try:
                if self._conn.recv_bytes() == _READY:
                    return
            except EOFError:
                pass
        self._kill()
        self._stopped = "did not start"
        raise self._error(PlantCrashed, (
            f"{self.path.name}: the plant process did not start within {STARTUP_TIMEOUT_S:g} s "
            f"({_describe_exit(self._process.exitcode)})"))

    def _error(self, cls: type[CosimError], message: str) -> CosimError:
        log = self._log_lines()[-5:]
        error = cls(message + ("; the FMU said last:\n" + "\n".join(log) if log else ""))
        error.time_s = self.time_s  # as SimulationError carries it
        return error

    def _at(self) -> str:
        return "" if np.isnan(self.time_s) else f" at t = {self.time_s:.6g} s"

    def _kill(self) -> None:
        self._process.kill()
        self._process.join(5.0)

    def _log_lines(self) -> list[str]:
        try:
            text = self._log_path.read_text(errors="replace")
        except OSError:
            return []
        return [json.loads(line) for line in text.splitlines() if line.startswith('"')]


def _describe_exit(exitcode: int | None) -> str:
    if exitcode is None:
        return "stopped answering"
    if exitcode < 0:
        sig = signal.Signals(-exitcode)
        return f"was killed by {sig.name} ({signal.strsignal(sig)})"
    return f"exited with status {exitcode}"


def _rebuild_error(payload: bytes, fmu_name: str) -> Exception:
    """The child's exception as the master's: a CosimError of the same type and message."""
    try:
        info = json.loads(payload)
        cls = _ERROR_TYPES.get(info["type"])
        message, time_s, trace = str(info["message"]), info.get("time_s"), info.get("traceback")
    except (ValueError, KeyError, TypeError):
        return PlantCrashed(f"{fmu_name}: the plant process sent a garbled reply")
    if cls is None:  # a bug, not the user's doing: keep it visible as one
        return RuntimeError(f"{fmu_name}: unexpected error in the plant process:\n{trace}")
    if cls is errors.SimulationError:
        return cls(message, time_s)
    error = cls(message)
    error.time_s = time_s
    return error


def _stop(process: multiprocessing.process.BaseProcess, conn: Connection, log_path: Path) -> None:
    """End the child (it exits by itself after close; kill it otherwise) and reap it."""
    conn.close()
    process.join(2.0)
    if process.is_alive():
        process.kill()
        process.join(5.0)
    log_path.unlink(missing_ok=True)


# -- the child ------------------------------------------------------------------------------

class _FileLog(FmuLog):
    """FmuLog that also appends each message to a file at once, so that it outlives a crash."""

    def __init__(self, path: str) -> None:
        super().__init__()
        self._file = open(path, "w", buffering=1, encoding="utf-8")

    def add(self, status: int, category: bytes | None, message: bytes | None) -> None:
        super().add(status, category, message)
        self._file.write(json.dumps(self.messages[-1]) + "\n")

    def extend(self, messages: list[str]) -> None:
        self.messages += messages
        self._file.writelines(json.dumps(m) + "\n" for m in messages)

    def clear(self) -> None:
        self.messages.clear()
        self._file.seek(0)
        self._file.truncate()


def _die_with_parent() -> None:
    """Linux: have the kernel kill this process if the master dies (no orphaned hung FMUs)."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _serve(conn: Connection, fmu_path: str, interface: PlantInterface, kind: str, rtol: float,
           instance_name: str, log_path: str, event_tol_s: float, integrator: str) -> None:
    """The child's loop: answer requests until close or end-of-file."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the master's to handle
    _die_with_parent()
    from cosim.plant.adapter import FmuPlant

    log = _FileLog(log_path)
    plant: FmuPlant | None = None
    n_in = len(interface.inputs())
    inputs = np.empty(n_in)
    conn.send_bytes(_READY)
    while True:
        try:
            request = conn.recv_bytes()
        except (EOFError, OSError):
            break
        op = request[:1]
        try:
            if op == _STEP:
                assert plant is not None
                values = np.frombuffer(request, dtype="<f8", offset=1)
                inputs[:] = values[2:]
                reply = plant.step(float(values[0]), float(values[1]), inputs).tobytes()
            elif op == _LOAD:
                plant = FmuPlant(fmu_path, interface, kind=kind, rtol=rtol,
                                 instance_name=instance_name, event_tol_s=event_tol_s,
                                 integrator=integrator)
                log.extend(plant.log.messages)  # anything logged while instantiating
                plant.log = log
                reply = json.dumps({"fmi_version": plant.fmi_version}).encode()
            elif op == _START:
                assert plant is not None
                args = json.loads(request[1:])
                reply = plant.start(args["start_s"], np.array(args["inputs"], dtype=float),
                                    args["parameters"]).tobytes()
            elif op == _OUTPUTS:
                assert plant is not None
                reply = plant.outputs().tobytes()
            elif op == _RESET:
                assert plant is not None
                plant.reset()
                log.clear()
                reply = b""
            elif op == _CLOSE:
                if plant is not None:
                    plant.close()
                conn.send_bytes(_OK)
                break
            else:
                raise ValueError(f"unknown request {op!r}")
            conn.send_bytes(_OK + reply)
        except Exception as e:  # every failure goes back to the master, which decides
            conn.send_bytes(_ERR + json.dumps({
                "type": type(e).__name__ if isinstance(e, CosimError) else "",
                "message": str(e), "time_s": getattr(e, "time_s", None),
                "traceback": traceback.format_exc()}).encode())
    conn.close()


__all__ = ["DEFAULT_TIMEOUT_S", "INTERFACES", "IsolatedPlant"]
