"""Fault-injection FMUs for the tests, built from C once per test session by FMPy's tooling.

`faults.c` is a harmless stand-in for the maglev plant (the project's variable names, the
equilibrium held) that crashes, aborts, hangs, returns a bad status or outputs NaN when its
parameters say so; `FAULT_INTERFACE` drives it like the real plant, and `fault_parameters`
chooses the fault for one run (`FmuPlant.start(..., parameters=...)`).
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

from cosim.plant.roles import OperatingPoint, PlantInterface, Signal
from fmu.builder import _output_to

MODEL_IDENTIFIER = "MaglevFaults"
SOURCE = Path(__file__).with_name("faults.c")
FMI_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")

# fault codes of faults.c
FAULTS = {"none": 0, "segfault": 1, "abort": 2, "hang": 3, "discard": 4, "error": 5,
          "fatal": 6, "nan": 7, "warning": 8, "exit": 9}
CALLS = {"doStep": 0, "exitInitializationMode": 1, "getReal": 2}
CRASH_IN_INSTANTIATE = "crash-in-instantiate"  # an instance name, see faults.c
LOG_IN_INSTANTIATE = "log-in-instantiate"  # an instance name: logs one line
ELFOSABI_FREEBSD = 9  # e_ident[EI_OSABI]: glibc loads only SYSV (0) and GNU (3) libraries

# The equilibrium the FMU holds: a controller regulating about it outputs ~0.
FAULT_INTERFACE = PlantInterface(
    voltage=Signal("V_coil"), rail_velocity=Signal("zt_dot"), mass=Signal("M"),
    gap=Signal("G"), current=Signal("I"), velocity=Signal("Z_dot"),
    operating_point=OperatingPoint(gap_m=0.015, current_A=10.0, voltage_V=100.0),
)

_VARIABLES = (  # name, causality, variability, start (value references 0, 1, ...: faults.c)
    ("V_coil", "input", "continuous", 100.0),
    ("zt_dot", "input", "continuous", 0.0),
    ("M", "input", "continuous", 1000.0),
    ("G", "output", "continuous", 0.015),
    ("I", "output", "continuous", 10.0),
    ("Z_dot", "output", "continuous", 0.0),
    ("fault", "parameter", "fixed", 0.0),
    ("fault_time", "parameter", "fixed", 0.0),
    ("fault_call", "parameter", "fixed", 0.0),
    ("discard_max_step", "parameter", "fixed", 0.0),
)


def fault_parameters(fault: str, time_s: float = 0.0, call: str = "doStep",
                     discard_max_step_s: float = 0.0) -> dict[str, float]:
    """Start values that make the FMU misbehave with `fault` in `call` from `time_s` on."""
    return {"fault": float(FAULTS[fault]), "fault_time": time_s,
            "fault_call": float(CALLS[call]), "discard_max_step": discard_max_step_s}


def model_description(guid: str = "{0f6a4e8e-6e1d-4a53-9d2b-6d1c2bfa11e5}") -> str:
    rows = []
    for vr, (name, causality, variability, start) in enumerate(_VARIABLES):
        initial = ' initial="exact"' if causality == "output" else ""
        rows.append(f'    <ScalarVariable name="{name}" valueReference="{vr}" '
                    f'causality="{causality}" variability="{variability}"{initial}>'
                    f'<Real start="{start!r}"/></ScalarVariable>')
    outputs = [i + 1 for i, v in enumerate(_VARIABLES) if v[1] == "output"]
    unknowns = "\n".join(f'      <Unknown index="{i}" dependencies=""/>' for i in outputs)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{MODEL_IDENTIFIER}" guid="{guid}"
    generationTool="maglev-cosim tests/faults" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUstate="true" canNotUseMemoryManagementFunctions="true">
    <SourceFiles><File name="faults.c"/></SourceFiles>
  </CoSimulation>
  <LogCategories>
    <Category name="logStatusWarning"/>
    <Category name="logStatusError"/>
  </LogCategories>
  <ModelVariables>
{chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}
    </Outputs>
  </ModelStructure>
</fmiModelDescription>
"""


@dataclass(frozen=True)
class FaultFmus:
    """The built fault FMU and variants of it that cannot be loaded."""

    fmu: Path  # MaglevFaults.fmu
    # a library the dynamic loader refuses although its ELF header passes the header check
    # (cosim.plant.load): the OS ABI byte says FreeBSD, so loading fails in FMPy itself
    bad_library: Path


def build_fault_fmus(out_dir: Path) -> FaultFmus:
    """Write the source-FMU layout, compile it with fmpy.build (CMake) and zip it (~3 s)."""
    import fmpy
    from fmpy.build import build_platform_binary
    from fmpy.util import create_zip_archive

    unzipdir, build_dir = out_dir / "MaglevFaults", out_dir / "cmake"
    sources = unzipdir / "sources"
    sources.mkdir(parents=True)
    build_dir.mkdir()
    shutil.copy2(SOURCE, sources / SOURCE.name)
    for name in FMI_HEADERS:
        shutil.copy2(Path(fmpy.__file__).parent / "c-code" / name, sources / name)
    (unzipdir / "modelDescription.xml").write_text(model_description())
    log = out_dir / "build.log"
    try:
        with _output_to(log):  # cmake's output, which fmpy.build does not capture
            build_platform_binary(unzipdir, build_dir=build_dir)
    except subprocess.CalledProcessError as e:
        raise RuntimeError(f"building the fault FMU failed:\n{log.read_text()[-3000:]}") from e
    fmu = out_dir / f"{MODEL_IDENTIFIER}.fmu"
    create_zip_archive(fmu, unzipdir)

    bad = out_dir / "BadLibrary.fmu"
    library = f"binaries/{fmpy.platform}/{MODEL_IDENTIFIER}{fmpy.sharedLibraryExtension}"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == library:
                data = data[:7] + bytes([ELFOSABI_FREEBSD]) + data[8:]
            dst.writestr(info, data)
    return FaultFmus(fmu=fmu, bad_library=bad)


_built: dict[Path, FaultFmus] = {}


def fault_fmus_in(base: Path) -> FaultFmus:
    """Built once per base folder: test modules import the fixture, each gets its own copy of
    it, so the session-wide build is cached here."""
    if base not in _built:
        out = base / "fault-fmus"
        out.mkdir()
        _built[base] = build_fault_fmus(out)
    return _built[base]
