"""Build the MaglevSuspension FMUs (FMI 2.0 and FMI 3.0, each with Model Exchange and
Co-Simulation) from the C sources in `fmu/model` and `fmu/src`.

For each FMI version `fmu.source_fmu` writes a source-FMU layout into a temporary directory,
`fmpy.build.build_platform_binary` compiles it with CMake, and the directory is zipped. The
FMUs keep `sources/`, so `fmpy compile` rebuilds them on another platform.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from fmu.source_fmu import (
    MODEL_DIR,
    PACKAGE_DIR,
    SRC_DIR,
    FmuBuildError,
    ModelSource,
    plant_source,
    source_files,
    write_source_fmu,
)

BUILD_DIR = PACKAGE_DIR / "build"

__all__ = ["BUILD_DIR", "MODEL_DIR", "FmuBuildError", "FmuPaths", "ModelSource", "build_fmus",
           "ensure_fmus"]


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


def _compile(model: ModelSource, unzipdir: Path, build_dir: Path, all_warnings: bool,
             warnings_as_errors: bool) -> None:
    from fmpy.build import build_platform_binary

    log = build_dir.parent / f"{build_dir.name}.log"
    options = {"CMAKE_COMPILE_WARNING_AS_ERROR:BOOL": "ON" if warnings_as_errors else "OFF",
               # export the FMI functions only (the FMI headers mark them visible): internal
               # names such as reset or doStep must neither interpose on an importer's symbols
               # nor be interposed by them, and calls between them need no indirection
               "CMAKE_C_VISIBILITY_PRESET:STRING": "hidden"}
    if os.name != "nt":
        # fmpy's CMakeLists does not link libm; without it sqrt/pow resolve only in importers
        # that happen to have libm loaded already (Python does, a C master may not)
        options["CMAKE_C_STANDARD_LIBRARIES:STRING"] = "-lm"
    if sys.platform.startswith("linux"):
        # no static symbol table in the shipped binary (a fifth of its size): the FMU carries
        # its sources, and `fmpy compile` rebuilds them with symbols for a debugger
        options["CMAKE_SHARED_LINKER_FLAGS:STRING"] = "-s"
    try:
        with _output_to(log):
            build_platform_binary(unzipdir, build_dir=build_dir, all_warnings=all_warnings,
                                  cmake_options=options)
    except (subprocess.CalledProcessError, OSError) as e:
        tail = "\n".join(log.read_text(errors="replace").splitlines()[-40:])
        raise FmuBuildError(
            f"compiling the {model.identifier} FMU in {unzipdir} failed ({e}); check that "
            f"cmake and a C compiler (e.g. gcc) are installed and the C sources in "
            f"{model.model_dir} and {SRC_DIR} compile. Last lines of the build output:\n{tail}"
        ) from None


def _paths(model: ModelSource, out_dir: Path) -> FmuPaths:
    return FmuPaths(out_dir / f"{model.identifier}.fmu", out_dir / f"{model.identifier}_fmi3.fmu")


def build_fmus(out_dir: Path | None = None, *, all_warnings: bool = False,
               warnings_as_errors: bool = False, model: ModelSource | None = None
               ) -> FmuPaths:
    """Build `MaglevSuspension.fmu` (FMI 2.0) and `MaglevSuspension_fmi3.fmu` (FMI 3.0), or
    those of another `model`, in `out_dir` (default `fmu/build/`). Raises FmuBuildError if the
    tools or the build fail."""
    from fmpy.util import create_zip_archive

    model = model or plant_source()
    out_dir = Path(out_dir) if out_dir is not None else BUILD_DIR
    out_dir.mkdir(parents=True, exist_ok=True)
    _check_tools()
    paths = _paths(model, out_dir)
    with tempfile.TemporaryDirectory(prefix="maglev-fmu-") as tmp:
        for version in (2, 3):
            unzipdir = Path(tmp) / f"fmi{version}"
            build_dir = Path(tmp) / f"cmake{version}"
            build_dir.mkdir()
            write_source_fmu(unzipdir, version, model)
            _compile(model, unzipdir, build_dir, all_warnings, warnings_as_errors)
            target = paths.for_version(version)
            partial = target.with_suffix(".fmu.tmp")
            create_zip_archive(partial, unzipdir)
            partial.replace(target)  # never leave a half-written FMU behind
    return paths


def ensure_fmus() -> FmuPaths:
    """The FMUs in `fmu/build/`, rebuilt only if missing or older than any source file."""
    paths = _paths(plant_source(), BUILD_DIR)
    newest_source = max(p.stat().st_mtime for p in source_files())
    if all(p.is_file() and p.stat().st_mtime >= newest_source for p in (paths.fmi2, paths.fmi3)):
        return paths
    return build_fmus(BUILD_DIR)
