"""The co-simulation master: steps a plant FMU and a Python controller at a fixed step."""

from cosim.errors import ConfigError, CosimError, PlantError, SimulationError
from cosim.run import RunResult, run

__all__ = ["ConfigError", "CosimError", "PlantError", "RunResult", "SimulationError", "run"]
