"""Model Exchange integration: the FMU's derivatives integrated by FMPy's CVode between
communication points, the inputs held (zero-order hold)."""

from __future__ import annotations

import numpy as np
from fmpy.fmi1 import FMICallException

from cosim.errors import SimulationError
from cosim.plant.fmi_calls import WARNING


class ModelExchange:
    """Continuous-time mode of an initialised FMU, advanced one communication step at a time."""

    def __init__(self, plant) -> None:
        self.plant = plant
        self._solver = None
        self._rhs_error: Exception | None = None

    def enter_continuous_time(self) -> None:
        """After exitInitializationMode: the event iteration, then continuous-time mode."""
        plant = self.plant
        fmu = plant.fmu
        update = fmu.newDiscreteStates if plant.is_fmi2 else fmu.updateDiscreteStates
        while update()[0]:  # discrete states need another update
            pass
        fmu.enterContinuousTimeMode()
        from fmpy.sundials import CVodeSolver

        nx = len(plant.model_description.derivatives)
        get_dx = fmu.getDerivatives if plant.is_fmi2 else fmu.getContinuousStateDerivatives
        self._rhs_error = None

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
            input=_NoInput(), startTime=plant.time_s, relativeTolerance=plant.rtol,
            maxNumSteps=100_000,
        )

    def step_values(self, t_s: float, step_s: float, voltage: float, rail_velocity: float,
                    mass: float) -> tuple[float, float, float]:
        """FmuPlant.step_values: set inputs, integrate over [t, t + h], get outputs."""
        plant = self.plant
        raw = plant._raw
        raw.in_values[0], raw.in_values[1], raw.in_values[2] = plant._in.to_fmu_values(
            voltage, rail_velocity, mass)
        status = raw.set_inputs()
        if status > WARNING:
            plant._failed(raw.set_name, status, "step", t_s)
        plant.time_s = t_s
        with plant._fmi_errors("step"):
            self._integrate(t_s, t_s + step_s)
        plant.time_s = t_s + step_s
        status = raw.get_outputs()
        if status > WARNING:
            plant._failed(raw.get_name, status, "reading outputs", plant.time_s)
        return plant._out.to_si_values(raw.out_values)

    def _integrate(self, t_s: float, t_next: float) -> None:
        plant = self.plant
        # Inputs jump at every communication point (zero-order hold), so restart the solver
        # there instead of letting its history straddle the discontinuity.
        self._solver.reset(t_s)
        try:
            self._solver.step(t_s, t_next)
        except RuntimeError as e:
            if self._rhs_error is not None:
                raise self._rhs_error from e
            raise SimulationError(
                f"the ODE solver failed at t = {t_s:.6g} s on {plant.path.name}: {e}", t_s
            ) from e
        plant.fmu.setTime(t_next)
        enter_event_mode, terminate = plant.fmu.completedIntegratorStep()
        if terminate or enter_event_mode:  # no events were declared (plant_check refuses them)
            raise SimulationError(
                f"{plant.path.name} asked to {'terminate' if terminate else 'enter event mode'}"
                f" at t = {t_next:.6g} s; the master's Model Exchange integration handles no "
                "events: run it with --interface cs" + plant.log.quoted(), t_next)

    def reset(self) -> None:
        self._solver = None
