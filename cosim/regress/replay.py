"""The plant alone: an FMU driven from a table of inputs, without a controller.

Row k of the input table (FMU variable names, FMU units) is held over [t_k, t_k+1] — the
master's zero-order hold — and every output variable of the FMU is recorded at each t_k, in FMU
units, as the cross-check layout stores them.
"""

from __future__ import annotations

import numpy as np

from cosim.errors import ConfigError, SimulationError
from cosim.plant import FmuPlant
from cosim.regress.reference import as_table


def replay(plant: FmuPlant, inputs: np.ndarray) -> tuple[np.ndarray, str]:
    """Run the open, unstarted plant through the input table: (time and outputs, error message).

    A plant failure (say the gap closes) ends the table at the last time reached, so that the
    comparator reports where the result stops; the message says why ("" when it completed).
    """
    roles = plant.interface.inputs()
    missing = [s.name for s in roles.values() if s.name not in inputs.dtype.names]
    if missing:
        raise ConfigError(f"the input table has no column {', '.join(map(repr, missing))} for "
                          f"the inputs of {plant.path.name}")
    t = inputs["time"]
    u_si = np.column_stack([s.scale * inputs[s.name] + s.offset for s in roles.values()])
    md = plant.model_description
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    vrs = [v.valueReference for v in outputs]
    get = plant.fmu.getReal if plant.is_fmi2 else plant.fmu.getFloat64
    rows = np.full((len(t), len(outputs) + 1), np.nan)
    rows[:, 0] = t
    reached, message = 0, ""
    try:
        plant.start(float(t[0]), u_si[0])
        rows[0, 1:] = get(vrs)
        reached = 1
        for k in range(len(t) - 1):
            plant.step(float(t[k]), float(t[k + 1] - t[k]), u_si[k])
            rows[k + 1, 1:] = get(vrs)
            reached = k + 2
    except SimulationError as e:
        message = str(e)
    return as_table(["time", *(v.name for v in outputs)], rows[:reached]), message
