"""The co-simulation master: steps a plant FMU and a Python controller at a fixed step.

`run` and `RunResult` (cosim.run) are imported on first use of their names: the command line
imports this package for every subcommand, and most of them never simulate.
"""

from cosim.errors import ConfigError, CosimError, PlantError, SimulationError

_RUN_NAMES = ("RunResult", "run")


def __getattr__(name: str):
    if name in _RUN_NAMES:
        import cosim.run as run_module

        return getattr(run_module, name)
    raise AttributeError(f"module 'cosim' has no attribute {name!r}")


__all__ = ["ConfigError", "CosimError", "PlantError", "SimulationError", *_RUN_NAMES]
