"""Plant maps onto the project's own variable names, for tests that need a map of some FMU."""

from pathlib import Path


def project_map(fmu: Path | str, plant: str = "", tail: str = "", gap: str = '"G"',
                velocity: str = '"Z_dot"') -> str:
    """TOML mapping every role to the project's names; `plant` adds [plant] lines, `tail`
    whole sections after [outputs]."""
    return f"""\
[plant]
fmu = "{fmu}"
{plant}
[inputs]
voltage = "V_coil"
rail_velocity = "zt_dot"
mass = "M"
[outputs]
gap = {gap}
current = "I"
velocity = {velocity}
{tail}"""
