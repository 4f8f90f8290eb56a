"""The co-simulation master: steps a plant FMU and a Python controller at a fixed step.

`cosim.run` (the function) and `cosim.RunResult` are loaded when first used, not when the package
is imported: the command line (cosim.__main__) and its helpers import parts of the package that
need neither numpy nor FMPy before those (~0.15 s) are loaded.
"""

import sys
import types
from importlib import import_module

from cosim.errors import ConfigError, CosimError, PlantError, SimulationError

__all__ = ["ConfigError", "CosimError", "PlantError", "RunResult", "SimulationError", "run"]


def __getattr__(name: str):
    if name in ("run", "RunResult"):
        import_module("cosim.run")  # binds both names here (see _Package)

        return globals()[name]
    raise AttributeError(f"module 'cosim' has no attribute {name!r}")


class _Package(types.ModuleType):
    """The package, whose attribute `run` is the function cosim.run.run: importing the module
    cosim.run binds it as the package's attribute `run` (every import of a submodule does), and
    that binding is taken as the module's function instead, with RunResult beside it."""

    def __setattr__(self, name: str, value) -> None:
        if name == "run" and isinstance(value, types.ModuleType):
            super().__setattr__("RunResult", value.RunResult)
            value = value.run
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
