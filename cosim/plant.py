"""A plant FMU driven through its interface roles, by Co-Simulation or Model Exchange.

Names are resolved to value references once, when the plant is opened; per step the master only
sets three inputs, advances, and reads three outputs (all SI, converted with the roles' scales).
"""

from __future__ import annotations

import os
from ctypes import byref
from pathlib import Path

import numpy as np
from fmpy import extract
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

from cosim.errors import PlantError, SimulationError
from cosim.interface import PlantInterface, Signal
from cosim.plant_check import ResolvedRole, inspect_plant

INTERFACES = ("cs", "me")


class FmuLog:
    """The FMU's own log messages, kept so that an error can quote them."""

    def __init__(self) -> None:
        self.messages: list[str] = []

    def add(self, status: int, category: bytes | None, message: bytes | None) -> None:
        label = ["OK", "Warning", "Discard", "Error", "Fatal", "Pending"][min(status, 5)]
        text = (message or b"").decode("utf-8", "replace")
        self.messages.append(f"[{label}] {text}")

    def tail(self, n: int = 5) -> str:
        return "\n".join(self.messages[-n:])


class FmuPlant:
    """One instance of a plant FMU; `start` then `step` repeatedly, then `close`."""

    def __init__(
        self,
        fmu_path: str | os.PathLike,
        interface: PlantInterface,
        kind: str = "cs",
        rtol: float = 1e-10,
        instance_name: str = "plant",
    ) -> None:
        self.path = Path(fmu_path)
        self.interface = interface
        self.kind = kind
        self.rtol = rtol
        self.log = FmuLog()
        if kind not in INTERFACES:
            raise PlantError(f"unknown interface {kind!r}: use one of {', '.join(INTERFACES)}")
        report = inspect_plant(self.path, interface, kind)
        if report.problems:
            raise PlantError("; ".join(report.problems))
        md = report.model_description
        self.model_description = md
        self.fmi_version = md.fmiVersion
        type_ = md.coSimulation if kind == "cs" else md.modelExchange
        variables = {v.name: v for v in md.modelVariables}
        self._variables = variables
        roles = {r.role: r for r in report.roles}
        self._in = _Port([roles[name] for name in interface.inputs()])
        self._out = _Port([roles[name] for name in interface.outputs()])
        self._par_vrs, self._par_values = _parameter_refs(interface.parameters, variables,
                                                          self.path.name)
        cwd = os.getcwd()  # FMPy may leave the working directory changed if loading fails
        try:
            self._unzipdir = extract(str(self.path))
            args = dict(guid=md.guid, unzipDirectory=self._unzipdir,
                        modelIdentifier=type_.modelIdentifier, instanceName=instance_name)
            is2 = md.fmiVersion.startswith("2.")
            cls = {("cs", True): FMU2Slave, ("cs", False): FMU3Slave,
                   ("me", True): FMU2Model, ("me", False): FMU3Model}[(kind, is2)]
            self.fmu = cls(**args)
            self._instantiate(is2)
        except PlantError:
            raise
        except Exception as e:
            raise PlantError(f"cannot load {self.path.name}: {e}") from e
        finally:
            os.chdir(cwd)
        self.is_fmi2 = md.fmiVersion.startswith("2.")
        self._set = self.fmu.setReal if self.is_fmi2 else self.fmu.setFloat64
        self._get = self.fmu.getReal if self.is_fmi2 else self.fmu.getFloat64
        self._solver = None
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
            extra_vrs, extra_values = _parameter_refs(parameters, self._variables, self.path.name)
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
            if self.kind == "me":
                self._enter_continuous_time()
        return self.outputs()

    def step(self, t_s: float, step_s: float, inputs_si: np.ndarray) -> np.ndarray:
        """Hold inputs over [t, t + h], advance, and return the SI outputs at t + h."""
        self.time_s = t_s
        with self._fmi_errors("step"):
            self.set_inputs(inputs_si)
            if self.kind == "cs":
                self.fmu.doStep(t_s, step_s)
            else:
                self._integrate(t_s, t_s + step_s)
        self.time_s = t_s + step_s
        return self.outputs()

    def set_inputs(self, inputs_si: np.ndarray) -> None:
        """Voltage, rail velocity (and mass, where mapped) in SI."""
        self._set(self._in.vrs, self._in.to_fmu(inputs_si))

    def outputs(self) -> np.ndarray:
        with self._fmi_errors("reading outputs"):
            return self._out.to_si(self._get(self._out.vrs))

    def reset(self) -> None:
        """Back to the instantiated state (fmiReset), ready for another `start`: a sweep reuses
        one instance instead of loading the FMU again."""
        with self._fmi_errors("reset"):
            self.fmu.reset()
        self._solver = None
        self.log.messages.clear()

    def close(self) -> None:
        try:
            self.fmu.terminate()
        except Exception:  # an FMU in its error state may refuse to terminate; free it anyway
            pass
        try:
            self.fmu.freeInstance()
        except Exception:
            pass

    def __enter__(self) -> FmuPlant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- Model Exchange ---------------------------------------------------------------------

    def _enter_continuous_time(self) -> None:
        fmu = self.fmu
        update = fmu.newDiscreteStates if self.is_fmi2 else fmu.updateDiscreteStates
        while update()[0]:  # discrete states need another update
            pass
        fmu.enterContinuousTimeMode()
        from fmpy.sundials import CVodeSolver

        nx = len(self.model_description.derivatives)
        get_dx = fmu.getDerivatives if self.is_fmi2 else fmu.getContinuousStateDerivatives
        self._rhs_error: Exception | None = None

        def derivatives(dx, n):
            try:
                get_dx(dx, n)
            except FMICallException as e:  # ctypes would swallow it: keep it, make CVode fail
                self._rhs_error = e
                np.ctypeslib.as_array(dx, (n,))[:] = np.nan

        class _NoInput:
            def apply(self, t):
                pass

        self._solver = CVodeSolver(
            nx=nx, nz=0, get_x=fmu.getContinuousStates, set_x=fmu.setContinuousStates,
            get_dx=derivatives, get_z=lambda z, n: None,
            get_nominals=fmu.getNominalsOfContinuousStates, set_time=fmu.setTime,
            input=_NoInput(), startTime=self.time_s, relativeTolerance=self.rtol,
            maxNumSteps=100_000,
        )

    def _integrate(self, t_s: float, t_next: float) -> None:
        # Inputs jump at every communication point (zero-order hold), so restart the solver
        # there instead of letting its history straddle the discontinuity.
        self._solver.reset(t_s)
        try:
            self._solver.step(t_s, t_next)
        except RuntimeError as e:
            if self._rhs_error is not None:
                raise self._rhs_error from e
            raise SimulationError(
                f"the ODE solver failed at t = {t_s:.6g} s on {self.path.name}: {e}", t_s
            ) from e
        self.fmu.setTime(t_next)
        self.fmu.completedIntegratorStep()

    # -- errors -----------------------------------------------------------------------------

    def _fmi_errors(self, what: str):
        return _FmiErrors(self, what)


class _FmiErrors:
    """Turns an FMI error status into a SimulationError naming the call, time and FMU log."""

    def __init__(self, plant: FmuPlant, what: str) -> None:
        self.plant, self.what = plant, what

    def __enter__(self) -> None:
        return None

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None and issubclass(exc_type, FMICallException):
            p = self.plant
            log = p.log.tail()
            raise SimulationError(
                f"{p.path.name}: {exc.function} returned an error during {self.what} at "
                f"t = {p.time_s:.6g} s" + (f"; the FMU said:\n{log}" if log else ""),
                p.time_s,
            ) from exc
        return False


class _Port:
    """Value references and SI conversion of a group of roles, resolved once."""

    def __init__(self, roles: list[ResolvedRole]) -> None:
        self.vrs = [r.value_reference for r in roles]
        self.scale = np.array([r.scale for r in roles])
        self.offset = np.array([r.offset for r in roles])

    def to_fmu(self, si: np.ndarray) -> list[float]:
        return ((si[: len(self.vrs)] - self.offset) / self.scale).tolist()

    def to_si(self, values) -> np.ndarray:
        return self.scale * np.asarray(values) + self.offset


def _parameter_refs(parameters: dict[str, float], variables: dict, fmu_name: str):
    vrs, values = [], []
    for name, value in parameters.items():
        if name not in variables:
            raise PlantError(f"{fmu_name} has no parameter {name!r}: check the plant map")
        vrs.append(variables[name].valueReference)
        values.append(float(value))
    return vrs, values


__all__ = ["FmuPlant", "FmuLog", "INTERFACES", "Signal"]
