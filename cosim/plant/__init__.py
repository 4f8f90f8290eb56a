"""The plant side: everything that opens, checks, maps, steps, integrates or isolates an FMU.

`FmuPlant`, `FmuLog` and `INTERFACES` (cosim.plant.adapter) are imported on first use of
their names, so that importing a light module of the package (the roles, say) does not load
FMPy.
"""

_ADAPTER_NAMES = ("FmuPlant", "FmuLog", "INTERFACES")


def __getattr__(name: str):
    if name in _ADAPTER_NAMES:
        from cosim.plant import adapter

        return getattr(adapter, name)
    raise AttributeError(f"module 'cosim.plant' has no attribute {name!r}")


__all__ = list(_ADAPTER_NAMES)
