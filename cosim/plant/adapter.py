"""A plant FMU driven through its interface roles, by Co-Simulation or Model Exchange.

Names are resolved to value references once, when the plant is opened; per step the master only
sets three inputs, advances, and reads three outputs (all SI, converted with the roles' scales).
This module opens, instantiates, initialises, resets and closes the FMU; stepping is
cosim.plant.cosimulation's (CS) or cosim.plant.model_exchange's (ME), the unit conversion
cosim.plant.ports', and the FMU's log and error messages cosim.plant.log's.
"""

from __future__ import annotations

import os
import shutil
from ctypes import byref
from pathlib import Path

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Model,
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.fmi3 import FMU3Model, FMU3Slave

from cosim.errors import PlantError
from cosim.plant.archive import FmuArchive, safe_extract
from cosim.plant.check import inspect_plant
from cosim.plant.cosimulation import cs_step_values
from cosim.plant.fmi_calls import WARNING, RawCalls
from cosim.plant.load import load_error_message
from cosim.plant.log import FmiErrors, FmuLog
from cosim.plant.model_exchange import EVENT_TOL_S, Event, ModelExchange
from cosim.plant.ports import Port, parameter_refs
from cosim.plant.roles import PlantInterface, Signal

INTERFACES = ("cs", "me")


# A PythonFMU binary keeps its Python state in a static shared pointer, which the C++ runtime
# destroys at process exit; the library's own unload hook then resets that same pointer again,
# on freed memory. glibc may or may not notice, depending on the heap's history: the run
# succeeds, then the process aborts at exit ("corrupted double-linked list", SIGABRT). FMPy's
# freeLibrary does not prevent it, as such a library cannot be unloaded (it has C++ unique
# symbols), so its hooks always run at exit. Calling that hook while the pointer is alive
# empties it (the instance holds its own reference until it is freed), and the exit-time
# reset then finds nothing to free. The hook's name identifies such a binary.
EMBEDDED_PYTHON_RELEASE = "finalizePythonInterpreter"


def release_embedded_python(fmu: FMU2Slave | FMU2Model | FMU3Slave | FMU3Model) -> bool:
    """Run a PythonFMU binary's release hook (see above) if the FMU's library has one; returns
    whether it had. With the host's interpreter already running the hook never finalises
    Python, and the next Instantiate makes the state again."""
    try:
        release = fmu.dll[EMBEDDED_PYTHON_RELEASE]
    except AttributeError:  # any other FMU
        return False
    release.restype = None
    release.argtypes = []
    release()
    return True


class FmuPlant:
    """One instance of a plant FMU; `start` then `step` repeatedly, then `close`."""

    def __init__(
        self,
        fmu_path: str | os.PathLike | FmuArchive,
        interface: PlantInterface,
        kind: str = "cs",
        rtol: float = 1e-10,
        instance_name: str = "plant",
        event_tol_s: float = EVENT_TOL_S,
        integrator: str = "dopri5",
    ) -> None:
        """fmu_path: the FMU, or its archive as `open_archive` checked it (then it is not
        read or parsed again, only extracted); kind: "cs" or "me"; rtol, event_tol_s and
        integrator ("dopri5" or "cvode"): the Model Exchange integration's
        (cosim.plant.model_exchange); a CS FMU integrates with its own."""
        self.path = Path(fmu_path)
        self.interface = interface
        self.kind = kind
        self.rtol = rtol
        self.event_tol_s = event_tol_s
        self.integrator = integrator
        self.log = FmuLog()
        if kind not in INTERFACES:
            raise PlantError(f"unknown interface {kind!r}: use one of {', '.join(INTERFACES)}")
        report = inspect_plant(fmu_path, interface, kind)
        if report.problems:
            raise PlantError("; ".join(report.problems))
        self.archive = report.archive
        md = report.model_description
        self.model_description = md
        self.fmi_version = md.fmiVersion
        type_ = md.coSimulation if kind == "cs" else md.modelExchange
        variables = {v.name: v for v in md.modelVariables}
        self._variables = variables
        roles = {r.role: r for r in report.roles}
        self.roles = roles  # each role's variable and conversion to SI, as resolved
        self._in = Port([roles[name] for name in interface.inputs()])
        self._out = Port([roles[name] for name in interface.outputs()])
        self._par_vrs, self._par_values = parameter_refs(interface.parameters, variables,
                                                          self.path.name)
        cwd = os.getcwd()  # FMPy may leave the working directory changed if loading fails
        self._unzipdir = str(safe_extract(report.archive))  # checked: not read again
        try:
            args = dict(guid=md.guid, unzipDirectory=self._unzipdir,
                        modelIdentifier=type_.modelIdentifier, instanceName=instance_name)
            is2 = md.fmiVersion.startswith("2.")
            cls = {("cs", True): FMU2Slave, ("cs", False): FMU3Slave,
                   ("me", True): FMU2Model, ("me", False): FMU3Model}[(kind, is2)]
            self.fmu = cls(**args)
            self._instantiate(is2)
        except BaseException as e:  # a Ctrl-C too: the extracted files go, whatever stops it
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            if isinstance(e, PlantError) or not isinstance(e, Exception):
                raise
            raise PlantError(load_error_message(self.path, self._unzipdir, md, kind, e,
                                                self.log.tail())) from e
        finally:
            os.chdir(cwd)
        self._closed = False
        self.is_fmi2 = md.fmiVersion.startswith("2.")
        self._set = self.fmu.setReal if self.is_fmi2 else self.fmu.setFloat64
        # A discarded step can be redone shorter only by an FMU that restores its state and
        # takes any step size (FMI: canGetAndSetFMUstate, canHandleVariableCommunication...).
        redo = kind == "cs" and bool(type_.canGetAndSetFMUstate
                                     and type_.canHandleVariableCommunicationStepSize)
        self._raw = RawCalls(self.fmu, self.is_fmi2, kind == "cs", self._in.vrs,
                              self._out.vrs, redo)
        self._me: ModelExchange | None = None
        if kind == "me":
            try:
                self._me = ModelExchange(self, event_tol_s, integrator)
            except BaseException:
                self.close()  # the instance and extracted files, as for a failed load
                raise
        # step_values(t_s, step_s, voltage, rail_velocity, mass) -> (gap, current, velocity):
        # `step` on Python floats, in SI, the master's hot path (no array is made; mass is
        # ignored if the plant has no mass input)
        self.step_values = cs_step_values(self) if kind == "cs" else self._me.step_values
        self.time_s = float("nan")

    def _instantiate(self, is2: bool) -> None:
        if is2:
            def logger(env, instance, status, category, message):  # FMI 2 signature
                self.log.add(status, category, message)
            from fmpy import calloc, free
            from fmpy.logging import addLoggerProxy

            cb = fmi2CallbackFunctions()
            cb.logger = fmi2CallbackLoggerTYPE(logger)
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            addLoggerProxy(byref(cb))  # formats the FMU's printf-style message in C
            self._callbacks = cb
            self.fmu.instantiate(callbacks=cb, loggingOn=False)
        else:
            def logger(env, status, category, message):  # FMI 3 signature
                self.log.add(status, category, message)
            self.fmu.instantiate(loggingOn=False, logMessage=logger)

    # -- running ----------------------------------------------------------------------------

    def start(self, start_s: float, inputs_si: np.ndarray,
              parameters: dict[str, float] | None = None) -> np.ndarray:
        """Initialise at start_s with the given inputs; returns the SI outputs there.

        parameters: start values for this run, on top of the interface's (e.g. a sweep's
        perturbed Rc); names are checked against the model description.
        """
        self.time_s = start_s
        vrs, values = self._par_vrs, self._par_values
        if parameters:
            extra_vrs, extra_values = parameter_refs(parameters, self._variables, self.path.name)
            override = dict(zip(vrs, values, strict=True)) | dict(
                zip(extra_vrs, extra_values, strict=True))
            vrs, values = list(override), list(override.values())
        with self._fmi_errors("initialisation"):
            fmu = self.fmu
            if self.is_fmi2:
                fmu.setupExperiment(startTime=start_s)
            if vrs:
                self._set(vrs, values)
            self._set(self._in.vrs, self._in.to_fmu(inputs_si))
            if self.is_fmi2:
                fmu.enterInitializationMode()
            else:
                fmu.enterInitializationMode(startTime=start_s)
            fmu.exitInitializationMode()
            if self._me is not None:
                self._me.enter_continuous_time()
        return self.outputs()

    def step(self, t_s: float, step_s: float, inputs_si: np.ndarray) -> np.ndarray:
        """Hold inputs over [t, t + h], advance, and return the SI outputs at t + h."""
        mass = inputs_si[2] if len(inputs_si) > 2 else 0.0
        return np.array(self.step_values(t_s, step_s, inputs_si[0], inputs_si[1], mass))

    def set_inputs(self, inputs_si: np.ndarray) -> None:
        """Voltage, rail velocity (and mass, where mapped) in SI."""
        raw = self._raw
        raw.in_values[: raw.n_in] = self._in.to_fmu(inputs_si)
        status = raw.set_inputs()
        if status > WARNING:
            self._failed(raw.set_name, status, "setting inputs", self.time_s)

    def outputs(self) -> np.ndarray:
        raw = self._raw
        status = raw.get_outputs()
        if status > WARNING:
            self._failed(raw.get_name, status, "reading outputs", self.time_s)
        return self._out.to_si(list(raw.out_values))

    def _failed(self, function: str, status: int, what: str, t_s: float) -> None:
        """A raw call's error status as FMPy would raise it, turned into the same
        SimulationError (call, time and FMU log) as every wrapped call."""
        self.time_s = t_s
        with self._fmi_errors(what):
            raise FMICallException(function=function, status=status)

    def reset(self) -> None:
        """Back to the instantiated state (fmiReset), ready for another `start`: a sweep reuses
        one instance instead of loading the FMU again."""
        with self._fmi_errors("reset"):
            self.fmu.reset()
        self.log.messages.clear()

    def close(self) -> None:
        """Terminate, free the instance and the library, and delete the extracted files."""
        if self._closed:
            return
        self._closed = True
        try:
            self.fmu.terminate()
        except Exception:  # an FMU in its error state may refuse to terminate; free it anyway
            pass
        if self._raw.save_state is not None and self._raw.state:
            self._raw.free_state()
        if self._me is not None:
            self._me.close()
        release_embedded_python(self.fmu)
        try:
            self.fmu.freeInstance()
        except Exception:
            pass
        shutil.rmtree(self._unzipdir, ignore_errors=True)

    @property
    def events(self) -> list[Event] | None:
        """The events of this run so far (Model Exchange: located by the master's
        integration); None for Co-Simulation, whose FMU handles its events unseen."""
        return self._me.events if self._me is not None else None

    def __enter__(self) -> FmuPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- errors -----------------------------------------------------------------------------

    def _fmi_errors(self, what: str) -> FmiErrors:
        return FmiErrors(self, what)


__all__ = ["FmuPlant", "FmuLog", "INTERFACES", "Signal"]
