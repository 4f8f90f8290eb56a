"""A plant FMU driven through its interface roles, by Co-Simulation or Model Exchange.

Names are resolved to value references once, when the plant is opened; per step the master only
sets three inputs, advances, and reads three outputs (all SI, converted with the roles' scales).

Those three calls per step (set, doStep, get) go straight to the FMU's C functions through
ctypes (cosim.plant.fmi_calls); everything else (instantiate, initialise, reset, Model
Exchange) goes through FMPy.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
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

from cosim.errors import PlantError, SimulationError
from cosim.plant.archive import safe_extract
from cosim.plant.check import ResolvedRole, inspect_plant
from cosim.plant.fmi_calls import DISCARD, WARNING, RawCalls
from cosim.plant.roles import PlantInterface, Signal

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
        self._unzipdir = str(safe_extract(self.path, kind))
        try:
            args = dict(guid=md.guid, unzipDirectory=self._unzipdir,
                        modelIdentifier=type_.modelIdentifier, instanceName=instance_name)
            is2 = md.fmiVersion.startswith("2.")
            cls = {("cs", True): FMU2Slave, ("cs", False): FMU3Slave,
                   ("me", True): FMU2Model, ("me", False): FMU3Model}[(kind, is2)]
            self.fmu = cls(**args)
            self._instantiate(is2)
        except Exception as e:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            if isinstance(e, PlantError):
                raise
            raise PlantError(f"cannot load {self.path.name}: {e}") from e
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
        if kind == "cs":
            # A closure instead of the method: it reads its buffers and FMI handles as cell
            # variables, not attributes, which saves ~0.2 µs of a ~3 µs step.
            self.step_values = _cs_step_values(self)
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
        mass = inputs_si[2] if len(inputs_si) > 2 else 0.0
        return np.array(self.step_values(t_s, step_s, inputs_si[0], inputs_si[1], mass))

    def step_values(self, t_s: float, step_s: float, voltage: float, rail_velocity: float,
                    mass: float) -> tuple[float, float, float]:
        """`step` on Python floats: (gap, current, velocity) in SI at t + h.

        The master's hot path: no array is made. mass is ignored if the plant has no mass input.
        (A Co-Simulation plant replaces this method by `_cs_step_values`'s closure.)
        """
        raw = self._raw
        raw.in_values[0], raw.in_values[1], raw.in_values[2] = self._in.to_fmu_values(
            voltage, rail_velocity, mass)
        status = raw.set_inputs()
        if status > WARNING:
            self._failed(raw.set_name, status, "step", t_s)
        self.time_s = t_s
        with self._fmi_errors("step"):
            self._integrate(t_s, t_s + step_s)
        self.time_s = t_s + step_s
        status = raw.get_outputs()
        if status > WARNING:
            self._failed(raw.get_name, status, "reading outputs", self.time_s)
        return self._out.to_si_values(raw.out_values)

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

    def _redo_discarded(self, t_s: float, step_s: float) -> None:
        """doStep returned Discard: go back to t_s and cover the step in halves, each half
        split again while it is discarded, down to step_s / MAX_SPLIT; then give up."""
        raw, name = self._raw, self.path.name
        self.time_s = t_s
        if raw.save_state is None:
            raise SimulationError(
                f"{name}: {raw.do_step_name} discarded the step at t = {t_s:.6g} s and the FMU "
                "cannot redo it shorter (it does not declare both canGetAndSetFMUstate and "
                "canHandleVariableCommunicationStepSize)" + self._log_tail(), t_s)
        h_min = step_s / MAX_SPLIT

        def cover(t: float, h: float) -> None:  # the saved state is the one at t
            self._checked(raw.restore_state(), raw.restore_name, t)
            half = h / 2
            if half < h_min:
                raise SimulationError(
                    f"{name}: {raw.do_step_name} discarded the step at t = {t_s:.6g} s even "
                    f"when split to h = {2 * half:.3g} s" + self._log_tail(), t_s)
            for t_sub in (t, t + half):
                self._checked(raw.save_state(), raw.save_name, t_sub)
                raw.now.value, raw.step.value = t_sub, half
                status = raw.do_step()
                if status == DISCARD:
                    cover(t_sub, half)
                else:
                    self._checked(status, raw.do_step_name, t_sub)

        cover(t_s, step_s)

    def _checked(self, status: int, function: str, t_s: float) -> None:
        if status > WARNING:
            self._failed(function, status, "step", t_s)

    def _log_tail(self) -> str:
        log = self.log.tail()
        return f"; the FMU said:\n{log}" if log else ""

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
        self._solver = None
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
        try:
            self.fmu.freeInstance()
        except Exception:
            pass
        shutil.rmtree(self._unzipdir, ignore_errors=True)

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
        enter_event_mode, terminate = self.fmu.completedIntegratorStep()
        if terminate or enter_event_mode:  # no events were declared (plant_check refuses them)
            raise SimulationError(
                f"{self.path.name} asked to {'terminate' if terminate else 'enter event mode'} "
                f"at t = {t_next:.6g} s; the master's Model Exchange integration handles no "
                "events: run it with --interface cs" + self._log_tail(), t_next)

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
            raise SimulationError(
                f"{p.path.name}: {exc.function} returned an error during {self.what} at "
                f"t = {p.time_s:.6g} s" + p._log_tail(), p.time_s,
            ) from exc
        return False


MAX_SPLIT = 64  # a discarded step is redone in halves down to 1/64 of the communication step


def _cs_step_values(plant: FmuPlant) -> Callable[[float, float, float, float, float],
                                                  tuple[float, float, float]]:
    """FmuPlant.step_values for Co-Simulation: set inputs, doStep, get outputs (raw calls)."""
    raw, port_in, port_out = plant._raw, plant._in, plant._out
    values, y, now, step = raw.in_values, raw.out_values, raw.now, raw.step
    set_inputs, do_step, get_outputs = raw.set_inputs, raw.do_step, raw.get_outputs
    save_state = raw.save_state
    failed = plant._failed
    convert_in, convert_out = not port_in.identity, not port_out.identity

    def step_values(t_s: float, step_s: float, voltage: float, rail_velocity: float,
                    mass: float) -> tuple[float, float, float]:
        if convert_in:
            voltage, rail_velocity, mass = port_in.to_fmu_values(voltage, rail_velocity, mass)
        values[0], values[1], values[2] = voltage, rail_velocity, mass
        status = set_inputs()
        if status > WARNING:
            failed(raw.set_name, status, "step", t_s)
        if save_state is not None:
            status = save_state()
            if status > WARNING:
                failed(raw.save_name, status, "step", t_s)
        now.value, step.value = t_s, step_s
        status = do_step()
        if status == DISCARD:
            plant._redo_discarded(t_s, step_s)
        elif status > WARNING:
            failed(raw.do_step_name, status, "step", t_s)
        plant.time_s = t_s + step_s
        status = get_outputs()
        if status > WARNING:
            failed(raw.get_name, status, "reading outputs", t_s + step_s)
        if convert_out:
            return port_out.to_si_values(y)
        return y[0], y[1], y[2]

    return step_values


class _Port:
    """Value references and SI conversion of a group of roles, resolved once."""

    def __init__(self, roles: list[ResolvedRole]) -> None:
        self.vrs = [r.value_reference for r in roles]
        self.scale = np.array([r.scale for r in roles])
        self.offset = np.array([r.offset for r in roles])
        # The same numbers as Python floats for the per-step arithmetic (IEEE results are the
        # same as numpy's elementwise ones, without making arrays).
        self.scale_f = self.scale.tolist() + [1.0] * (3 - len(roles))
        self.offset_f = self.offset.tolist() + [0.0] * (3 - len(roles))
        # SI already (the project's own plant): skip the arithmetic, whose result would be
        # the same value (x·1 + 0 = x; only a −0.0 output would come out as +0.0 through it)
        self.identity = all(r.scale == 1.0 and r.offset == 0.0 for r in roles)

    def to_fmu_values(self, *si: float) -> tuple[float, ...]:
        """to_fmu on Python floats (three: voltage, rail velocity, mass), the same doubles."""
        s, o = self.scale_f, self.offset_f
        return (si[0] - o[0]) / s[0], (si[1] - o[1]) / s[1], (si[2] - o[2]) / s[2]

    def to_si_values(self, values) -> tuple[float, float, float]:
        """to_si on three Python floats (gap, current, velocity), the same doubles."""
        s, o = self.scale_f, self.offset_f
        return s[0] * values[0] + o[0], s[1] * values[1] + o[1], s[2] * values[2] + o[2]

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
