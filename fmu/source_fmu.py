"""The source-FMU layout of MaglevSuspension for FMI 2.0 or 3.0: model description (from the
variable table), C sources, FMI headers copied from FMPy, start_values.h and, for FMI 3,
buildDescription.xml. `fmu.builder` compiles it.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import uuid
from pathlib import Path
from xml.etree import ElementTree as ET

from fmu.variables import (
    DISPLAY_UNITS,
    LOG_CATEGORIES,
    UNITS,
    VARIABLES,
    Variable,
    initial_dependencies,
    is_initial_unknown,
    runtime_dependencies,
)

MODEL_IDENTIFIER = "MaglevSuspension"
PACKAGE_DIR = Path(__file__).resolve().parent
MODEL_DIR = PACKAGE_DIR / "model"
SRC_DIR = PACKAGE_DIR / "src"

C_SOURCES = {2: ["model.c", "instance.c", "cosimulation.c", "fmi2Functions.c"],
             3: ["model.c", "instance.c", "cosimulation.c", "fmi3Functions.c"]}
FMI_HEADERS = {2: ["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"],
               3: ["fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"]}

DESCRIPTION = ("Nonlinear EMS maglev suspension (Yang, Zolotas, Chen et al.), corrected "
               "equations of MODEL.md")


class FmuBuildError(RuntimeError):
    """The FMUs could not be built; the message names what failed and the fix."""


def _value_references() -> dict[str, int]:
    """The value references declared in config.h, checked against the variable table."""
    text = (MODEL_DIR / "config.h").read_text()
    declared = {name: int(vr) for name, vr in re.findall(r"\bvr_(\w+)\s*=\s*(\d+)", text)}
    by_c_name = {v.c_name: v.name for v in VARIABLES}
    if set(declared) != set(by_c_name):
        raise FmuBuildError(
            "fmu/model/config.h and the VARIABLES table of fmu/variables.py disagree: "
            f"only in config.h {sorted(set(declared) - set(by_c_name))}, only in the table "
            f"{sorted(set(by_c_name) - set(declared))}; give every variable a vr_<name> = <n>"
        )
    return {by_c_name[c]: vr for c, vr in declared.items()}


def _num(x: float) -> str:
    return repr(float(x))


def _unit_definitions(parent: ET.Element) -> None:
    units = ET.SubElement(parent, "UnitDefinitions")
    for name, exponents in UNITS.items():
        unit = ET.SubElement(units, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in exponents.items()})
        if name in DISPLAY_UNITS:
            display, factor = DISPLAY_UNITS[name]
            ET.SubElement(unit, "DisplayUnit", name=display, factor=_num(factor))


def _common_header(root: ET.Element, version: int) -> None:
    sources = C_SOURCES[version]
    me = ET.SubElement(root, "ModelExchange", modelIdentifier=MODEL_IDENTIFIER,
                       canNotUseMemoryManagementFunctions="true")
    cs = ET.SubElement(root, "CoSimulation", modelIdentifier=MODEL_IDENTIFIER,
                       canHandleVariableCommunicationStepSize="true",
                       canNotUseMemoryManagementFunctions="true")
    if version == 3:
        for element in (me, cs):
            del element.attrib["canNotUseMemoryManagementFunctions"]  # not in FMI 3
        cs.set("hasEventMode", "false")
    else:
        for element in (me, cs):
            files = ET.SubElement(element, "SourceFiles")
            for name in sources:
                ET.SubElement(files, "File", name=name)
    _unit_definitions(root)
    categories = ET.SubElement(root, "LogCategories")
    for name, description in LOG_CATEGORIES.items():
        ET.SubElement(categories, "Category", name=name, description=description)
    ET.SubElement(root, "DefaultExperiment", startTime="0.0", stopTime="0.5", stepSize="0.001")


def _attributes(v: Variable) -> dict[str, str]:
    attributes = {"name": v.name}
    if v.causality != "local":
        attributes["causality"] = v.causality
    attributes["variability"] = v.variability
    if v.initial and not (v.causality == "parameter" and v.initial == "exact"):
        attributes["initial"] = v.initial
    attributes["description"] = v.description
    return attributes


def _type_attributes(v: Variable, reference: dict[str, str]) -> dict[str, str]:
    attributes = {}
    if v.unit:
        attributes["unit"] = v.unit
    if v.display_unit:
        attributes["displayUnit"] = v.display_unit
    if v.start is not None:
        attributes["start"] = _num(v.start)
    if v.nominal is not None:
        attributes["nominal"] = _num(v.nominal)
    if v.derivative_of:
        attributes["derivative"] = reference[v.derivative_of]
    return attributes


def _model_description(version: int, token: str, vrs: dict[str, int]) -> ET.Element:
    ordered = sorted(VARIABLES, key=lambda v: vrs[v.name])
    common = {"modelName": MODEL_IDENTIFIER, "description": DESCRIPTION,
              "generationTool": "maglev-cosim (fmu/source_fmu.py)",
              "variableNamingConvention": "structured"}
    if version == 2:
        root = ET.Element("fmiModelDescription", fmiVersion="2.0", guid=token,
                          numberOfEventIndicators="0", **common)
        # FMI 2 refers to variables by their 1-based position in ModelVariables
        ref = {v.name: str(i + 1) for i, v in enumerate(ordered)}
    else:
        root = ET.Element("fmiModelDescription", fmiVersion="3.0", instantiationToken=token,
                          **common)
        ref = {v.name: str(vrs[v.name]) for v in ordered}
    _common_header(root, version)

    variables = ET.SubElement(root, "ModelVariables")
    for v in ordered:
        if version == 2:
            sv = ET.SubElement(variables, "ScalarVariable", valueReference=str(vrs[v.name]),
                               **_attributes(v))
            ET.SubElement(sv, "Real", _type_attributes(v, ref))
        else:
            ET.SubElement(variables, "Float64", valueReference=str(vrs[v.name]),
                          **_attributes(v), **_type_attributes(v, ref))

    def unknown(parent: ET.Element, tag: str, v: Variable, deps: set[str]) -> None:
        order = sorted(deps, key=lambda d: vrs[d])
        key = "index" if version == 2 else "valueReference"
        ET.SubElement(parent, tag,
                      {key: ref[v.name], "dependencies": " ".join(ref[d] for d in order)})

    structure = ET.SubElement(root, "ModelStructure")
    groups = [
        ("Outputs", "Output", [v for v in ordered if v.causality == "output"],
         runtime_dependencies),
        ("Derivatives", "ContinuousStateDerivative", [v for v in ordered if v.derivative_of],
         runtime_dependencies),
        ("InitialUnknowns", "InitialUnknown", [v for v in ordered if is_initial_unknown(v)],
         initial_dependencies),
    ]
    for fmi2_group, fmi3_tag, members, dependencies in groups:
        parent = ET.SubElement(structure, fmi2_group) if version == 2 else structure
        for v in members:
            unknown(parent, "Unknown" if version == 2 else fmi3_tag, v, dependencies(v))
    return root


def _build_description() -> ET.Element:
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    configuration = ET.SubElement(root, "BuildConfiguration", modelIdentifier=MODEL_IDENTIFIER)
    files = ET.SubElement(configuration, "SourceFileSet", language="C99")
    for name in C_SOURCES[3]:
        ET.SubElement(files, "SourceFile", name=name)
    return root


def _start_values_header(token: str) -> str:
    lines = ["/* Generated by fmu/source_fmu.py from fmu.parameters.PAPER: do not edit. */",
             "#ifndef START_VALUES_H", "#define START_VALUES_H", "",
             f'#define INSTANTIATION_TOKEN "{token}"']
    lines += [f"#define START_{v.c_name} {_num(v.start)}" for v in VARIABLES
              if v.start is not None]
    return "\n".join(lines + ["", "#endif", ""])


def _write_xml(element: ET.Element, path: Path) -> None:
    ET.indent(element)
    ET.ElementTree(element).write(path, encoding="UTF-8", xml_declaration=True)


def source_files() -> list[Path]:
    """Every file the FMUs are built from: a newer one makes ensure_fmus rebuild them."""
    return sorted([*MODEL_DIR.glob("*.[ch]"), *SRC_DIR.glob("*.[ch]"),
                   *(PACKAGE_DIR / name for name in ("parameters.py", "variables.py",
                                                     "source_fmu.py", "builder.py"))])


def _token(version: int) -> str:
    """A deterministic instantiation token: it changes whenever any input of the build does."""
    digest = hashlib.sha256(str(version).encode())
    for path in source_files():
        digest.update(path.read_bytes())
    digest.update(repr(VARIABLES).encode())
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16])) + "}"


def write_source_fmu(unzipdir: Path, version: int) -> None:
    """Write the source-FMU layout for FMI `version` (2 or 3) into `unzipdir`."""
    import fmpy

    vrs = _value_references()
    token = _token(version)
    sources = unzipdir / "sources"
    sources.mkdir(parents=True, exist_ok=True)
    for path in [*MODEL_DIR.glob("*.[ch]"), *SRC_DIR.glob("*.[ch]")]:
        if path.suffix == ".h" or path.name in C_SOURCES[version]:
            shutil.copy2(path, sources / path.name)
    c_code = Path(fmpy.__file__).parent / "c-code"
    for name in FMI_HEADERS[version]:
        shutil.copy2(c_code / name, sources / name)
    (sources / "start_values.h").write_text(_start_values_header(token))
    _write_xml(_model_description(version, token, vrs), unzipdir / "modelDescription.xml")
    if version == 3:
        _write_xml(_build_description(), sources / "buildDescription.xml")
