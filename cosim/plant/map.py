"""Plant maps: a TOML file that says which variable of someone else's FMU plays each role.

    [plant]
    fmu = "their_plant.fmu"        # relative to the map file
    interface = "cs"               # or "me"
    linear_model = "auto"          # auto | fmu | analytic | matrices (see below)
    isolate = false                # true: run the FMU in a child process (crash isolation)
    timeout_s = 10.0               # with isolate: the longest one FMI call may take
    behaviour_check = true         # false: skip cosim.plant.behaviour (a stand-in FMU, say)
    [inputs]
    voltage = "V_in"               # absolute coil voltage
    rail_velocity = "vr"
    mass = "m_total"               # optional
    [outputs]
    gap = { name = "airgap", unit = "mm" }     # a name, or a table: name / scale / offset / unit
    current = "i"
    velocity = { name = "v_up", scale = -1.0 }
    [operating_point]              # optional; else Go, Io, Vo of Table I (with [parameters])
    gap = 0.015
    current = 10.0
    voltage = 100.0
    [parameters]                   # optional start values set before initialisation
    R_coil = { value = 12.0, paper = "Rc" }    # paper: which Table I parameter it is
    fault = { value = 1.0, paper = "none" }    # none: not one of the paper's (no warning)
    Rc = 10.0                      # a Table I name is that parameter already
    [linear_model]                 # optional: x = [i, ż, gap − Go], u = V − Vo, d = ż_t
    A = [[...], [...], [...]]
    Bu = [...]
    Bd = [...]

linear_model: "fmu" linearises the FMU's Model Exchange interface numerically at the operating
point; "identify" estimates the model from short experiments on the FMU (cosim.plant.identify,
any interface); "analytic" uses the paper's model with the Table I values of [parameters];
"matrices" the [linear_model] table; "auto" (default) picks matrices if given, else fmu if the
FMU has Model Exchange, else identify.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers import LinearModel
from cosim.errors import PlantError
from cosim.plant.adapter import INTERFACES
from cosim.plant.roles import INPUT_ROLES, OUTPUT_ROLES, OperatingPoint, PlantInterface, Signal
from fmu.parameters import PAPER, PlantParameters

LINEAR_MODEL_SOURCES = ("auto", "fmu", "identify", "analytic", "matrices")
SECTIONS = {
    "plant": {"fmu", "interface", "linear_model", "isolate", "timeout_s", "behaviour_check"},
    "inputs": set(INPUT_ROLES),
    "outputs": set(OUTPUT_ROLES),
    "operating_point": {"gap", "current", "voltage"},
    "parameters": None,  # any FMU parameter name
    "linear_model": {"A", "Bu", "Bd", "C"},
}
REQUIRED_ROLES = {"inputs": ("voltage", "rail_velocity"), "outputs": OUTPUT_ROLES}
SIGNAL_KEYS = {"name", "scale", "offset", "unit"}
PARAMETER_KEYS = {"value", "paper"}
NOT_IN_PAPER = "none"  # paper = "none": a parameter that is none of Table I's (a fault switch)


@dataclass(frozen=True)
class PlantMap:
    path: Path
    fmu: Path | None
    interface: str
    plant: PlantInterface
    linear_model: str
    matrices: LinearModel | None
    isolate: bool = False
    timeout_s: float | None = None
    behaviour_check: bool = True
    # the FMU's parameter -> the Table I parameter it is (its own name where that is one)
    paper_names: dict[str, str] = field(default_factory=dict)
    not_in_paper: frozenset[str] = frozenset()  # paper = "none": not a physical parameter
    # "section.key" -> "map.toml, line N", so that a problem found later names its line
    lines: dict[str, str] = field(default_factory=dict)
    # what preparing a run said (cosim.plant.preflight), kept for summary.json
    notes: tuple[str, ...] = ()

    def design_parameters(self) -> PlantParameters:
        """Table I with the values the map sets on the FMU's parameters that are Table I ones
        (what 'analytic' designs with)."""
        return PAPER.with_values(**{self.paper_names[k]: v
                                    for k, v in self.plant.parameters.items()
                                    if k in self.paper_names})

    def unknown_to_design(self) -> list[str]:
        """The FMU parameters the map sets without saying which Table I parameter they are:
        an analytic design cannot take them into account."""
        return [k for k in self.plant.parameters
                if k not in self.paper_names and k not in self.not_in_paper]

    def line(self, section: str, key: str | None = None) -> str:
        """Where `key` of [section] is in the map (its section, or the file, if not there)."""
        return self.lines.get(f"{section}.{key}") or self.lines.get(section) or self.path.name


class _Where:
    """Finds the line of a key in the map, so a message can point at it."""

    def __init__(self, path: Path, text: str) -> None:
        self.path, self.lines = path, text.splitlines()

    def __call__(self, section: str, key: str | None = None) -> str:
        current = None
        for number, line in enumerate(self.lines, 1):
            header = re.match(r"\s*\[([^\]]+)\]", line)
            if header:
                current = header.group(1).strip()
                if key is None and current == section:
                    return f"{self.path.name}, line {number}"
            elif current == section and key and re.match(rf"\s*\"?{re.escape(key)}\"?\s*=", line):
                return f"{self.path.name}, line {number}"
        return f"{self.path.name}, [{section}]"


def load_plant_map(path: str | Path, fmu: str | Path | None = None) -> PlantMap:
    """Read and check a plant map; `fmu` (e.g. from --plant) overrides [plant].fmu."""
    path = Path(path)
    if path.is_dir():
        raise PlantError(f"plant map {path} is a directory, not a plant map: give the .toml file")
    if not path.is_file():
        raise PlantError(f"plant map {path} does not exist: check the path")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise PlantError(f"plant map {path} cannot be read ({e.strerror or e}): check its "
                         "permissions") from None
    try:
        text = raw.decode("utf-8")  # TOML is UTF-8, whatever the locale
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise PlantError(f"{path.name} is not valid TOML: byte {raw[e.start]:#04x} at line "
                         f"{line} is not UTF-8 (a TOML file is UTF-8 text): save it as "
                         "UTF-8") from None
    import tomllib  # only a mapped run reads TOML: not every command's start-up

    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PlantError(f"{path.name} is not valid TOML: {e}") from None
    where = _Where(path, text)
    for section, value in data.items():
        if section not in SECTIONS:
            raise PlantError(f"{where(section)}: unknown section [{section}]; the map has "
                             f"{', '.join(f'[{s}]' for s in SECTIONS)}")
        if not isinstance(value, dict):
            raise PlantError(f"{where(section)}: {section} must be a table ([{section}])")
        allowed = SECTIONS[section]
        for key in value:
            if allowed is not None and key not in allowed:
                kind = "role" if section in ("inputs", "outputs") else "key"
                raise PlantError(f"{where(section, key)}: unknown {kind} {key!r} in "
                                 f"[{section}]; known: {', '.join(sorted(allowed))}")

    plant = data.get("plant", {})
    interface = plant.get("interface", "cs")
    if interface not in INTERFACES:
        raise PlantError(f"{where('plant', 'interface')}: interface {interface!r} is not "
                         f"one of {', '.join(INTERFACES)}")
    source = plant.get("linear_model", "auto")
    if source not in LINEAR_MODEL_SOURCES:
        raise PlantError(f"{where('plant', 'linear_model')}: linear_model {source!r} is not "
                         f"one of {', '.join(LINEAR_MODEL_SOURCES)}")
    isolate = plant.get("isolate", False)
    if not isinstance(isolate, bool):
        raise PlantError(f"{where('plant', 'isolate')}: isolate must be true or false")
    behaviour_check = plant.get("behaviour_check", True)
    if not isinstance(behaviour_check, bool):
        raise PlantError(f"{where('plant', 'behaviour_check')}: behaviour_check must be true or "
                         "false")
    timeout_s = plant.get("timeout_s")
    if timeout_s is not None and (isinstance(timeout_s, bool)
                                  or not isinstance(timeout_s, int | float) or timeout_s <= 0):
        raise PlantError(f"{where('plant', 'timeout_s')}: timeout_s must be a positive number "
                         "of seconds")
    if "fmu" in plant and not isinstance(plant["fmu"], str):
        raise PlantError(f"{where('plant', 'fmu')}: fmu must be the FMU's path as a string, "
                         "e.g. fmu = \"plant.fmu\" (relative to the map)")
    fmu_path = Path(fmu) if fmu is not None else (
        (path.parent / plant["fmu"]).resolve() if "fmu" in plant else None)
    if fmu_path is None:
        raise PlantError(f"{where('plant')}: no FMU: set [plant] fmu = \"...\" (relative to "
                         "the map) or pass --plant FMU")

    signals: dict[str, Signal] = {}
    for section in ("inputs", "outputs"):
        table = data.get(section, {})
        for role in REQUIRED_ROLES[section]:
            if role not in table:
                raise PlantError(f"{where(section)}: the {role} role is not mapped: add "
                                 f"{role} = \"<variable name>\" to [{section}]")
        for role, spec in table.items():
            signals[role] = _signal(spec, where(section, role), role)

    parameters, paper_names, none_of_paper = _parameters(data.get("parameters", {}), where)
    design = PAPER.with_values(**{paper_names[k]: v for k, v in parameters.items()
                                  if k in paper_names})
    op = data.get("operating_point", {})
    for key, value in op.items():
        if not isinstance(value, int | float) or isinstance(value, bool) or not np.isfinite(value):
            raise PlantError(f"{where('operating_point', key)}: {key} must be a finite number "
                             "(SI)")
    operating_point = OperatingPoint(gap_m=float(op.get("gap", design.Go)),
                                     current_A=float(op.get("current", design.Io)),
                                     voltage_V=float(op.get("voltage", design.Vo)))
    matrices = _matrices(data["linear_model"], where) if "linear_model" in data else None
    if source == "matrices" and matrices is None:
        raise PlantError(f"{where('plant', 'linear_model')}: linear_model = \"matrices\" "
                         "needs a [linear_model] table with A, Bu and Bd")
    plant_interface = PlantInterface(
        voltage=signals["voltage"], rail_velocity=signals["rail_velocity"],
        mass=signals.get("mass"), gap=signals["gap"], current=signals["current"],
        velocity=signals["velocity"], operating_point=operating_point,
        parameters=parameters,
    )
    lines = {section: where(section) for section in data}
    lines |= {f"{section}.{key}": where(section, key) for section, table in data.items()
              for key in table}
    return PlantMap(path=path, fmu=fmu_path, interface=interface, plant=plant_interface,
                    linear_model=source, matrices=matrices, isolate=isolate,
                    timeout_s=None if timeout_s is None else float(timeout_s),
                    paper_names=paper_names, not_in_paper=frozenset(none_of_paper),
                    lines=lines, behaviour_check=behaviour_check)


def _parameters(table: dict, where) -> tuple[dict[str, float], dict[str, str], set[str]]:
    """[parameters]: FMU name -> value, FMU name -> the Table I parameter it is, and the names
    the map says are none of them."""
    table_i = PAPER.as_dict()
    values: dict[str, float] = {}
    paper: dict[str, str] = {}
    none_of_paper: set[str] = set()
    for name, spec in table.items():
        at = where("parameters", name)
        if isinstance(spec, dict):
            unknown = set(spec) - PARAMETER_KEYS
            if unknown:
                raise PlantError(f"{at}: unknown key(s) {', '.join(sorted(unknown))} for "
                                 f"parameter {name}; it takes value = <number> and "
                                 "paper = \"<Table I name>\"")
            if "value" not in spec:
                raise PlantError(f"{at}: parameter {name} needs value = <number>")
            value, paper_name = spec["value"], spec.get("paper")
            if paper_name is not None and paper_name not in (*table_i, NOT_IN_PAPER):
                raise PlantError(f"{at}: paper = {paper_name!r} of parameter {name} is not a "
                                 f"Table I parameter; known: {', '.join(table_i)}, or "
                                 f"\"{NOT_IN_PAPER}\" for one that is none of them")
        else:
            value, paper_name = spec, name if name in table_i else None
        if not isinstance(value, int | float) or isinstance(value, bool) or not (
                float(value) == float(value) and abs(float(value)) != float("inf")):
            raise PlantError(f"{at}: parameter {name} must be a finite number")
        if paper_name == NOT_IN_PAPER:
            none_of_paper.add(name)
        elif paper_name is not None:
            twice = [k for k, p in paper.items() if p == paper_name]
            if twice:
                raise PlantError(f"{at}: parameter {name} and {twice[0]} are both Table I's "
                                 f"{paper_name}: give paper = \"{paper_name}\" to one of them")
            paper[name] = paper_name
        values[name] = float(value)
    return values, paper, none_of_paper


def _signal(spec, where: str, role: str) -> Signal:
    if isinstance(spec, str):
        return Signal(spec)
    if not isinstance(spec, dict):
        raise PlantError(f"{where}: the {role} role must be a variable name or a table "
                         "{ name = ..., scale = ..., offset = ..., unit = ... }")
    unknown = set(spec) - SIGNAL_KEYS
    if unknown:
        raise PlantError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} for the {role} "
                         f"role; a role table takes {', '.join(sorted(SIGNAL_KEYS))}")
    if not isinstance(spec.get("name"), str):
        raise PlantError(f"{where}: the {role} role needs name = \"<variable name>\"")
    for key in ("scale", "offset"):
        if key in spec and (not isinstance(spec[key], int | float) or isinstance(spec[key], bool)
                            or not np.isfinite(spec[key])):  # TOML has nan and inf
            raise PlantError(f"{where}: {key} of the {role} role must be a finite number")
    if spec.get("scale", 1.0) == 0:
        raise PlantError(f"{where}: scale of the {role} role must not be zero")
    unit = spec.get("unit")
    if unit is not None and not isinstance(unit, str):
        raise PlantError(f"{where}: unit of the {role} role must be a string such as \"mm\"")
    return Signal(spec["name"], float(spec.get("scale", 1.0)), float(spec.get("offset", 0.0)),
                  unit)


def _matrices(table: dict, where) -> LinearModel:
    shapes = {"A": (3, 3), "Bu": (3, 1), "Bd": (3, 1), "C": (1, 3)}
    values = {}
    for key, shape in shapes.items():
        if key not in table:
            if key == "C":
                values[key] = np.array([[0.0, 0.0, 1.0]])  # y = gap deviation
                continue
            raise PlantError(f"{where('linear_model')}: [linear_model] needs {key}")
        try:
            values[key] = np.array(table[key], dtype=float).reshape(shape)
        except (ValueError, TypeError):
            raise PlantError(f"{where('linear_model', key)}: {key} must be numbers of shape "
                             f"{shape[0]}×{shape[1]}") from None
    return LinearModel(values["A"], values["Bu"], values["Bd"], values["C"], source="matrices")


def sweepable_parameters(plant_map: str | Path, fmu: str | Path | None = None
                         ) -> dict[str, str]:
    """The names a sweep's plant.<name> may use for the mapped plant, each with the FMU
    variable it sets: the FMU's own parameters, and the Table I name of each parameter the map
    says is one (so "plant.Rc" sweeps the FMU's R_coil where the map has paper = "Rc")."""
    from cosim.plant.check import inspect_plant

    pm = load_plant_map(plant_map, fmu=fmu)
    report = inspect_plant(pm.fmu, pm.plant, pm.interface)
    if report.model_description is None:
        raise PlantError(report.problems[0])
    names = {v.name: v.name for v in report.model_description.modelVariables
             if v.causality == "parameter" and v.variability != "constant"}
    return names | {paper: name for name, paper in pm.paper_names.items() if paper != name}
