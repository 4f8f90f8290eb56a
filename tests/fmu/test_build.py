"""Building the FMUs: from scratch, warning-free, valid, simulable, rebuildable with
`fmpy compile`, and a clear error when the tools are missing or the C does not compile."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
import zipfile
from dataclasses import replace
from pathlib import Path

import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

import fmu.builder as builder
from fmu import FmuPaths, build_fmus, ensure_fmus, source_fmu
from fmu.builder import FmuBuildError
from fmu.parameters import PAPER


@pytest.fixture(scope="module")
def fresh(tmp_path_factory: pytest.TempPathFactory) -> FmuPaths:
    """Built from scratch with -Wall -Wextra -Wpedantic and warnings as errors."""
    start = time.perf_counter()
    paths = build_fmus(tmp_path_factory.mktemp("fmus"), all_warnings=True,
                       warnings_as_errors=True)
    assert time.perf_counter() - start < 30  # measured about 2 s for both versions
    return paths


@pytest.mark.parametrize("version", (2, 3))
def test_fresh_build_validates(fresh: FmuPaths, version: int):
    path = fresh.for_version(version)
    assert path.name == ("MaglevSuspension.fmu" if version == 2 else "MaglevSuspension_fmi3.fmu")
    assert validate_fmu(str(path)) == []
    md = read_model_description(path)
    assert md.fmiVersion == f"{version}.0"
    assert md.modelExchange and md.coSimulation
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert [d.variable.name for d in md.derivatives] == ["der(I)", "der(Z_dot)", "der(G)"]
    by_name = {v.name: v for v in md.modelVariables}
    for name in ("Ms", "Go", "Rc", "Lc", "Io", "Nc", "Ap", "Bo", "g"):
        assert float(by_name[name].start) == getattr(PAPER, name)  # Table I, not retyped
    assert float(by_name["V_coil"].start) == PAPER.Vo
    assert by_name["Kb"].causality == by_name["Kf"].causality == "calculatedParameter"
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
    assert "sources/start_values.h" in names and "sources/model.c" in names
    assert any(n.endswith("Functions.h") for n in names)  # self-contained: FMI headers inside


@pytest.mark.parametrize("version", (2, 3))
@pytest.mark.parametrize("fmi_type", ("ModelExchange", "CoSimulation"))
def test_fresh_build_simulates(fresh: FmuPaths, version: int, fmi_type: str):
    result = simulate_fmu(fresh.for_version(version), fmi_type=fmi_type, stop_time=0.2,
                          output_interval=1e-3, output=["G", "I", "Z_dot"])
    # at the paper's inputs the start state is the equilibrium; any solver keeps it to 1e-9 m
    assert abs(result["G"] - PAPER.Go).max() < 1e-9
    assert len(result) == 201


def test_fmpy_compile_rebuilds_from_sources(fresh: FmuPaths, tmp_path: Path):
    stripped = tmp_path / "MaglevSuspension.fmu"
    with zipfile.ZipFile(fresh.fmi3) as src, zipfile.ZipFile(stripped, "w") as dst:
        for item in src.infolist():
            if not item.filename.startswith("binaries/"):
                dst.writestr(item, src.read(item))
    subprocess.run([sys.executable, "-m", "fmpy.cli", "compile", str(stripped)], check=True,
                   capture_output=True)
    result = simulate_fmu(stripped, fmi_type="CoSimulation", stop_time=0.01,
                          start_values={"V_coil": PAPER.Vo + 1.0})
    # more voltage, more force: with the paper's signs (Z_ddot = g - F/M, dG/dt = zt_dot - Z_dot)
    # the gap opens; the rebuilt binary computes the same physics (1.5e-7 m after 10 ms)
    assert 1e-7 < result["G"][-1] - PAPER.Go < 2e-7


def test_ensure_fmus_does_not_rebuild_current_fmus():
    first = ensure_fmus()
    stamp = first.fmi2.stat().st_mtime_ns
    assert ensure_fmus() == first
    assert first.fmi2.stat().st_mtime_ns == stamp


def test_missing_compiler_is_a_build_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    monkeypatch.setattr(builder.shutil, "which", lambda name: None)
    with pytest.raises(FmuBuildError, match="install"):
        build_fmus(tmp_path)


def test_compile_failure_is_a_build_error(monkeypatch: pytest.MonkeyPatch, tmp_path: Path):
    model = tmp_path / "model"
    shutil.copytree(builder.MODEL_DIR, model)
    (model / "model.c").write_text((model / "model.c").read_text() + "\nthis is not C;\n")
    monkeypatch.setattr(source_fmu, "MODEL_DIR", model)  # where the layout takes its C from
    with pytest.raises(FmuBuildError, match="failed") as error:
        build_fmus(tmp_path / "out")
    assert "model.c" in str(error.value)  # the compiler's complaint is in the message
    assert not (tmp_path / "out" / "MaglevSuspension.fmu").exists()


def test_a_model_that_disagrees_with_its_config_on_derivatives_is_a_build_error(tmp_path: Path):
    # config.h says PROVIDES_DIRECTIONAL_DERIVATIVE 1: a table that says otherwise would declare
    # a capability the binary lacks, or hide one it has
    model = replace(source_fmu.plant_source(), directional_derivatives=False)
    with pytest.raises(FmuBuildError, match="PROVIDES_DIRECTIONAL_DERIVATIVE 1, but "
                       "MaglevSuspension declares directional_derivatives=False"):
        build_fmus(tmp_path, model=model)
