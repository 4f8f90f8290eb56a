"""Build the MaglevSuspension FMUs (FMI 2.0 and FMI 3.0, each with Model Exchange and
Co-Simulation) from the C sources in `fmu/model` and `fmu/src`.

For each FMI version a source-FMU layout is written into a temporary directory:
`modelDescription.xml` generated from the one variable table `VARIABLES` below (so the two
descriptions cannot drift), `sources/` with the C files, the FMI headers copied from FMPy, a
generated `start_values.h` (start values from `fmu.parameters.PAPER`, so Table I lives only in
parameters.py) and, for FMI 3, `buildDescription.xml`. `fmpy.build.build_platform_binary` compiles
it with CMake and the directory is zipped. The FMUs keep `sources/`, so `fmpy compile` rebuilds
them on another platform.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from xml.etree import ElementTree as ET

from fmu.parameters import PAPER

MODEL_IDENTIFIER = "MaglevSuspension"
PACKAGE_DIR = Path(__file__).resolve().parent
MODEL_DIR = PACKAGE_DIR / "model"
SRC_DIR = PACKAGE_DIR / "src"
BUILD_DIR = PACKAGE_DIR / "build"

C_SOURCES = {2: ["model.c", "instance.c", "cosimulation.c", "fmi2Functions.c"],
             3: ["model.c", "instance.c", "cosimulation.c", "fmi3Functions.c"]}
FMI_HEADERS = {2: ["fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"],
               3: ["fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h"]}

DESCRIPTION = ("Nonlinear EMS maglev suspension (Yang, Zolotas, Chen et al.), corrected "
               "equations of MODEL.md")


class FmuBuildError(RuntimeError):
    """The FMUs could not be built; the message names what failed and the fix."""


@dataclass(frozen=True)
class FmuPaths:
    """The built FMUs: `fmi2` (FMI 2.0) and `fmi3` (FMI 3.0), each with ME and CS."""

    fmi2: Path
    fmi3: Path

    def for_version(self, version: int) -> Path:
        if version == 2:
            return self.fmi2
        if version == 3:
            return self.fmi3
        raise ValueError(f"FMI version must be 2 or 3, not {version!r}")


# --- the interface: one table for both FMI versions ---------------------------------------

# SI base-unit exponents of every unit used, and display units as (name, factor).
UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m2": {"m": 2},
    "A": {"A": 1},
    "A/s": {"A": 1, "s": -1},
    "T": {"kg": 1, "s": -2, "A": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "Ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
    "T.m/A": {"kg": 1, "m": 1, "s": -2, "A": -2},
    "N.m2/A2": {"kg": 1, "m": 3, "s": -2, "A": -2},
}
DISPLAY_UNITS: dict[str, tuple[str, float]] = {"m": ("mm", 1000.0), "m/s": ("mm/s", 1000.0)}


@dataclass(frozen=True)
class Variable:
    """One model variable. `depends_on` lists the operands of its equation; for a continuous
    state, those of its start value (the equilibrium)."""

    name: str
    causality: str
    variability: str
    unit: str | None
    description: str
    start: float | None = None
    initial: str | None = None
    derivative_of: str | None = None
    nominal: float | None = None
    display_unit: str | None = None
    depends_on: tuple[str, ...] = ()

    @property
    def c_name(self) -> str:
        """The identifier in config.h: der(I) -> der_I."""
        return re.sub(r"\W", "_", self.name).strip("_")


def _parameter(name: str, unit: str | None, description: str, start: float,
               display_unit: str | None = None) -> Variable:
    return Variable(name, "parameter", "fixed", unit, description, start=start, initial="exact",
                    display_unit=display_unit)


def _output(name: str, unit: str, description: str, depends_on: tuple[str, ...],
            nominal: float | None = None, display_unit: str | None = None) -> Variable:
    return Variable(name, "output", "continuous", unit, description, initial="calculated",
                    nominal=nominal, display_unit=display_unit, depends_on=depends_on)


def _derivative(state: str, unit: str, depends_on: tuple[str, ...]) -> Variable:
    return Variable(f"der({state})", "local", "continuous", unit, f"time derivative of {state}",
                    initial="calculated", derivative_of=state, depends_on=depends_on)


P = PAPER
VARIABLES: tuple[Variable, ...] = (
    Variable("time", "independent", "continuous", "s", "simulation time"),
    Variable("V_coil", "input", "continuous", "V", "absolute coil voltage", start=P.Vo),
    Variable("zt_dot", "input", "continuous", "m/s", "rail vertical velocity", start=0.0),
    Variable("M", "input", "continuous", "kg", "suspended mass", start=P.Ms),
    # G, I, Z_dot are the continuous states; they start at the equilibrium (Io, 0, Go)
    _output("G", "m", "air gap (continuous state)", ("Go",), P.Go, "mm"),
    _output("I", "A", "coil current (continuous state)", ("Io",), P.Io),
    _output("Z_dot", "m/s", "magnet vertical velocity (continuous state)", (), 1.0),
    _output("B", "T", "flux density B = Kb*I/G", ("Kb", "I", "G")),
    _output("F", "N", "magnet force F = Kf*I^2/G^2", ("Kf", "I", "G")),
    _output("Z_ddot", "m/s2", "magnet vertical acceleration g - F/M", ("g", "F", "M")),
    _derivative("I", "A/s", ("V_coil", "I", "Rc", "Lc", "Nc", "Ap", "Kb", "G", "der(G)")),
    _derivative("Z_dot", "m/s2", ("Z_ddot",)),
    _derivative("G", "m/s", ("zt_dot", "Z_dot")),
    _parameter("Ms", "kg", "nominal suspended mass", P.Ms),
    _parameter("Go", "m", "nominal air gap", P.Go, "mm"),
    _parameter("Rc", "Ohm", "coil resistance", P.Rc),
    _parameter("Lc", "H", "coil leakage inductance", P.Lc),
    _parameter("Io", "A", "nominal current", P.Io),
    _parameter("Nc", None, "coil turns", P.Nc),
    _parameter("Ap", "m2", "pole face area", P.Ap),
    _parameter("Bo", "T", "nominal flux density", P.Bo),
    _parameter("g", "m/s2", "gravitational acceleration", P.g),
    Variable("Kb", "calculatedParameter", "fixed", "T.m/A", "flux constant Bo*Go/Io",
             initial="calculated", depends_on=("Bo", "Go", "Io")),
    Variable("Kf", "calculatedParameter", "fixed", "N.m2/A2", "force constant Ms*g*Go^2/Io^2",
             initial="calculated", depends_on=("Ms", "g", "Go", "Io")),
    _parameter("rtol", None, "relative tolerance of the co-simulation solver", 1e-10),
    _parameter("atol", None, "absolute tolerance of the co-simulation solver, relative to "
               "the states' nominal values", 1e-10),
)
del P

LOG_CATEGORIES = {"logEvents": "initialization and mode changes",
                  "logStatusError": "errors: contact with the rail, non-finite values, misuse"}


def _value_references() -> dict[str, int]:
    """The value references declared in config.h, checked against the variable table."""
    text = (MODEL_DIR / "config.h").read_text()
    declared = {name: int(vr) for name, vr in re.findall(r"\bvr_(\w+)\s*=\s*(\d+)", text)}
    by_c_name = {v.c_name: v.name for v in VARIABLES}
    if set(declared) != set(by_c_name):
        raise FmuBuildError(
            "fmu/model/config.h and the VARIABLES table of fmu/builder.py disagree: "
            f"only in config.h {sorted(set(declared) - set(by_c_name))}, only in the table "
            f"{sorted(set(by_c_name) - set(declared))}; give every variable a vr_<name> = <n>"
        )
    return {by_c_name[c]: vr for c, vr in declared.items()}


_BY_NAME = {v.name: v for v in VARIABLES}
_STATES = {v.derivative_of for v in VARIABLES if v.derivative_of}


def _runtime_dependencies(v: Variable) -> set[str]:
    """The inputs and states an output or derivative depends on (FMI ModelStructure)."""
    if v.name in _STATES:
        return {v.name}
    found: set[str] = set()
    for d in v.depends_on:
        dep = _BY_NAME[d]
        if dep.causality == "input" or d in _STATES:
            found.add(d)
        elif dep.causality in ("output", "local"):
            found |= _runtime_dependencies(dep)
    return found


def _initial_dependencies(v: Variable) -> set[str]:
    """The inputs and exact parameters an initial unknown depends on, through the states'
    start values (the equilibrium) and the calculated parameters."""
    found: set[str] = set()
    for d in v.depends_on:
        dep = _BY_NAME[d]
        if dep.causality == "input" or dep.initial == "exact":
            found.add(d)
        else:
            found |= _initial_dependencies(dep)
    return found


def _is_initial_unknown(v: Variable) -> bool:
    return (v.causality in ("output", "calculatedParameter")
            or (v.initial == "calculated" and (v.derivative_of or v.name in _STATES)))


# --- writing the source FMU --------------------------------------------------------------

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
              "generationTool": "maglev-cosim fmu/builder.py",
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
         _runtime_dependencies),
        ("Derivatives", "ContinuousStateDerivative", [v for v in ordered if v.derivative_of],
         _runtime_dependencies),
        ("InitialUnknowns", "InitialUnknown", [v for v in ordered if _is_initial_unknown(v)],
         _initial_dependencies),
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
    lines = ["/* Generated by fmu/builder.py from fmu.parameters.PAPER: do not edit. */",
             "#ifndef START_VALUES_H", "#define START_VALUES_H", "",
             f'#define INSTANTIATION_TOKEN "{token}"']
    lines += [f"#define START_{v.c_name} {_num(v.start)}" for v in VARIABLES
              if v.start is not None]
    return "\n".join(lines + ["", "#endif", ""])


def _write_xml(element: ET.Element, path: Path) -> None:
    ET.indent(element)
    ET.ElementTree(element).write(path, encoding="UTF-8", xml_declaration=True)


def _source_files() -> list[Path]:
    return sorted([*MODEL_DIR.glob("*.[ch]"), *SRC_DIR.glob("*.[ch]"),
                   Path(__file__).resolve(), PACKAGE_DIR / "parameters.py"])


def _token(version: int) -> str:
    """A deterministic instantiation token: it changes whenever any input of the build does."""
    digest = hashlib.sha256(str(version).encode())
    for path in _source_files():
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


# --- compiling ---------------------------------------------------------------------------

@contextlib.contextmanager
def _output_to(log: Path) -> Iterator[None]:
    """Send this process's (and so cmake's) stdout and stderr to `log`."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with open(log, "wb") as f:
        os.dup2(f.fileno(), 1)
        os.dup2(f.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)


def _check_tools() -> None:
    if shutil.which("cmake") is None:
        raise FmuBuildError("cmake was not found on PATH: install it (pip install cmake, or "
                            "apt-get install cmake) to build the FMUs")
    if not any(shutil.which(cc) for cc in (os.environ.get("CC", "cc"), "cc", "gcc", "clang")):
        raise FmuBuildError("no C compiler was found (cc, gcc or clang): install one, e.g. "
                            "apt-get install gcc, to build the FMUs")


def _compile(unzipdir: Path, build_dir: Path, all_warnings: bool,
             warnings_as_errors: bool) -> None:
    from fmpy.build import build_platform_binary

    log = build_dir.parent / f"{build_dir.name}.log"
    options = {"CMAKE_COMPILE_WARNING_AS_ERROR:BOOL": "ON" if warnings_as_errors else "OFF"}
    if os.name != "nt":
        # fmpy's CMakeLists does not link libm; without it sqrt/pow resolve only in importers
        # that happen to have libm loaded already (Python does, a C master may not)
        options["CMAKE_C_STANDARD_LIBRARIES:STRING"] = "-lm"
    try:
        with _output_to(log):
            build_platform_binary(unzipdir, build_dir=build_dir, all_warnings=all_warnings,
                                  cmake_options=options)
    except (subprocess.CalledProcessError, OSError) as e:
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-40:])
        raise FmuBuildError(
            f"compiling the {MODEL_IDENTIFIER} FMU in {unzipdir} failed ({e}); check that "
            f"cmake and a C compiler (e.g. gcc) are installed and the C sources in "
            f"{MODEL_DIR} and {SRC_DIR} compile. Last lines of the build output:\n{tail}"
        ) from None


def build_fmus(out_dir: Path | None = None, *, all_warnings: bool = False,
               warnings_as_errors: bool = False) -> FmuPaths:
    """Build `MaglevSuspension.fmu` (FMI 2.0) and `MaglevSuspension_fmi3.fmu` (FMI 3.0) in
    `out_dir` (default `fmu/build/`). Raises FmuBuildError if the tools or the build fail."""
    from fmpy.util import create_zip_archive

    out_dir = Path(out_dir) if out_dir is not None else BUILD_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_tools()
    paths = FmuPaths(out_dir / f"{MODEL_IDENTIFIER}.fmu", out_dir / f"{MODEL_IDENTIFIER}_fmi3.fmu")
    with tempfile.TemporaryDirectory(prefix="maglev-fmu-") as tmp:
        for version in (2, 3):
            unzipdir = Path(tmp) / f"fmi{version}"
            build_dir = Path(tmp) / f"cmake{version}"
            build_dir.mkdir()
            write_source_fmu(unzipdir, version)
            _compile(unzipdir, build_dir, all_warnings, warnings_as_errors)
            target = paths.for_version(version)
            partial = target.with_suffix(".fmu.tmp")
            create_zip_archive(partial, unzipdir)
            partial.replace(target)  # never leave a half-written FMU behind
    return paths


def ensure_fmus() -> FmuPaths:
    """The FMUs in `fmu/build/`, rebuilt only if missing or older than any source file."""
    paths = FmuPaths(BUILD_DIR / f"{MODEL_IDENTIFIER}.fmu",
                     BUILD_DIR / f"{MODEL_IDENTIFIER}_fmi3.fmu")
    newest_source = max(p.stat().st_mtime for p in _source_files())
    if all(p.is_file() and p.stat().st_mtime >= newest_source for p in (paths.fmi2, paths.fmi3)):
        return paths
    return build_fmus(BUILD_DIR)
