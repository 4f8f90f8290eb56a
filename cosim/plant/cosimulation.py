"""Co-Simulation stepping: set inputs, doStep, get outputs, and a discarded step redone shorter.

The three calls go straight to the FMU's C functions (cosim.plant.fmi_calls). An FMU may
answer doStep with Discard (it could not complete the step: an internal solver gave up, say);
if it can restore its state and take any step size, the step is redone from the saved state in
halves, each half split again while it is discarded, down to 1/MAX_SPLIT of the step.
"""

from __future__ import annotations

from collections.abc import Callable

from cosim.errors import SimulationError
from cosim.plant.fmi_calls import DISCARD, WARNING

MAX_SPLIT = 64  # a discarded step is redone in halves down to 1/64 of the communication step

StepValues = Callable[[float, float, float, float, float], tuple[float, float, float]]


def cs_step_values(plant) -> StepValues:
    """FmuPlant.step_values for Co-Simulation: set inputs, doStep, get outputs (raw calls).

    A closure instead of a method: it reads its buffers and FMI handles as cell variables, not
    attributes, which saves ~0.2 µs of a ~3 µs step.
    """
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
            redo_discarded(plant, t_s, step_s)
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


def redo_discarded(plant, t_s: float, step_s: float) -> None:
    """doStep returned Discard: go back to t_s and cover the step in halves, each half
    split again while it is discarded, down to step_s / MAX_SPLIT; then give up."""
    raw, name = plant._raw, plant.path.name
    plant.time_s = t_s
    if raw.save_state is None:
        raise SimulationError(
            f"{name}: {raw.do_step_name} discarded the step at t = {t_s:.6g} s and the FMU "
            "cannot redo it shorter (it does not declare both canGetAndSetFMUstate and "
            "canHandleVariableCommunicationStepSize)" + plant.log.quoted(), t_s)
    h_min = step_s / MAX_SPLIT

    def checked(status: int, function: str, t: float) -> None:
        if status > WARNING:
            plant._failed(function, status, "step", t)

    def cover(t: float, h: float) -> None:  # the saved state is the one at t
        checked(raw.restore_state(), raw.restore_name, t)
        half = h / 2
        if half < h_min:
            raise SimulationError(
                f"{name}: {raw.do_step_name} discarded the step at t = {t_s:.6g} s even "
                f"when split to h = {2 * half:.3g} s" + plant.log.quoted(), t_s)
        for t_sub in (t, t + half):
            checked(raw.save_state(), raw.save_name, t_sub)
            raw.now.value, raw.step.value = t_sub, half
            status = raw.do_step()
            if status == DISCARD:
                cover(t_sub, half)
            else:
                checked(status, raw.do_step_name, t_sub)

    cover(t_s, step_s)
