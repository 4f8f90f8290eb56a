"""The plant: the nonlinear maglev suspension as FMUs built from C with FMPy's tooling.

`fmu.parameters` (Table I) is light and imported eagerly; the builder (which needs FMPy and a
compiler only when it runs) is imported on first use of its names.
"""

from fmu.parameters import PAPER, PlantParameters

_BUILDER_NAMES = ("FmuBuildError", "FmuPaths", "build_fmus", "ensure_fmus")


def __getattr__(name: str):
    if name in _BUILDER_NAMES:
        from fmu import builder

        return getattr(builder, name)
    raise AttributeError(f"module 'fmu' has no attribute {name!r}")


__all__ = ["PAPER", "PlantParameters", *_BUILDER_NAMES]
