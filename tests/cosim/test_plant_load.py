"""check-plant loads what it checks: a binary that cannot load here, or refuses its model
description, is a problem named by its file in the archive, in check-plant and in run alike."""

from __future__ import annotations

import os
import struct
import subprocess
import sys
from pathlib import Path

import fmpy
import pytest
from faults import (
    CRASH_IN_INSTANTIATE,
    FAULT_INTERFACE,
    LOG_IN_INSTANTIATE,
    archives,
    fault_fmus_in,
)

from cosim.plant.load import elf_problem, load_in_child

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = f"binaries/{fmpy.platform}/MaglevSuspension{fmpy.sharedLibraryExtension}"
linux_only = pytest.mark.skipif(fmpy.system != "linux", reason="ELF binaries")


def cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, timeout=300, env=env, cwd=cwd)


def assert_names_the_archive_file(text: str) -> None:
    assert LIBRARY in text
    assert "maglev-fmu-" not in text  # the deleted extraction folder
    assert "No such file or directory" not in text


UNLOADABLE = [
    (archives.empty_library, "is an empty file, not a shared library"),
    (archives.text_library, "is a text file (it starts '#!/bin/sh\\necho not a'), not "
     "a shared library"),
    (archives.lfs_pointer_library, "is a Git LFS pointer (a text file), not the shared library"),
    (archives.other_machine_library, "is built for AArch64, not for this machine (x86-64)"
     if os.uname().machine == "x86_64" else "is built for"),
    (archives.truncated_library, "is cut short: 4096 bytes, but its ELF headers describe"),
]


@linux_only
@pytest.mark.parametrize("make,expected", UNLOADABLE, ids=lambda v: getattr(v, "__name__", ""))
def test_check_plant_and_run_name_an_unloadable_binary(fmus, tmp_path, make, expected):
    fmu = make(fmus.fmi2, tmp_path / "plant.fmu")
    check = cli("check-plant", str(fmu))
    assert check.returncode == 1, check.stdout + check.stderr
    assert "no problems found" not in check.stdout and "Traceback" not in check.stderr
    problem = check.stdout.split("1 problem(s):\n- ", 1)[1]
    assert problem.startswith(f"plant.fmu: {LIBRARY} {expected}"), problem
    # the fix: the project's FMU has its sources; a Git LFS pointer needs the real file
    assert ("git lfs pull" if "LFS" in expected else "fmpy compile plant.fmu") in problem
    assert_names_the_archive_file(check.stdout)
    # the run refuses it in one line before extracting (a truncated copy would crash the
    # dynamic loader with SIGBUS, taking the whole master down)
    run = cli("run", "--plant", str(fmu), "--stop", "0.01", "--no-plot",
              "--out", str(tmp_path / "run"))
    assert run.returncode == 2, run.stderr
    assert run.stderr.count("\n") == 1 and expected in run.stderr
    assert_names_the_archive_file(run.stderr)


def test_a_guid_the_binary_refuses_is_reported_with_the_fmus_own_log(fmus, tmp_path):
    fmu = archives.wrong_guid(fmus.fmi2, tmp_path / "guid.fmu")
    check = cli("check-plant", str(fmu))
    assert check.returncode == 1, check.stdout + check.stderr
    assert "guid.fmu: fmi2Instantiate returned NULL: the FMU refused to instantiate" in (
        check.stdout)
    assert "wrong GUID {00000000-0000-0000-0000-000000000000}, expected {" in check.stdout
    run = cli("run", "--plant", str(fmu), "--stop", "0.01", "--no-plot",
              "--out", str(tmp_path / "run"))
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "fmi2Instantiate returned NULL" in run.stderr and "wrong GUID" in run.stderr


def test_a_good_plant_is_loaded_and_passes(fmus):
    check = cli("check-plant", str(fmus.fmi3), "--interface", "me")
    assert check.returncode == 0, check.stdout + check.stderr
    assert "loaded and instantiated for Model Exchange in a child process" in check.stdout
    assert "no problems found" in check.stdout


def test_a_loader_refusal_past_the_header_check_names_the_archive_file(tmp_path_factory):
    """The fault FMU's library with a FreeBSD OS ABI: the header check lets it through, the
    dynamic loader refuses it; the message still names the file by its place in the archive."""
    faulty = fault_fmus_in(tmp_path_factory.getbasetemp())
    check = load_in_child(faulty.bad_library, FAULT_INTERFACE, "cs")
    assert check.problem is not None
    assert check.problem.startswith("cannot load BadLibrary.fmu: Failed to load shared library "
                                    f"binaries/{fmpy.platform}/MaglevFaults")
    assert "OS ABI" in check.problem and "maglev-fmu-" not in check.problem


def test_a_crash_in_instantiate_is_a_problem_not_a_dead_checker(tmp_path_factory):
    faulty = fault_fmus_in(tmp_path_factory.getbasetemp())
    check = load_in_child(faulty.fmu, FAULT_INTERFACE, "cs", instance_name=CRASH_IN_INSTANTIATE)
    assert check.problem is not None and "SIGSEGV" in check.problem
    assert "during loading" in check.problem
    assert load_in_child(faulty.fmu, FAULT_INTERFACE, "cs").problem is None


def test_what_the_fmu_logs_while_instantiating_reaches_the_report(tmp_path_factory):
    faulty = fault_fmus_in(tmp_path_factory.getbasetemp())
    check = load_in_child(faulty.fmu, FAULT_INTERFACE, "cs", instance_name=LOG_IN_INSTANTIATE)
    assert check.problem is None
    assert check.log == [f"[OK] instantiated {LOG_IN_INSTANTIATE}"]


def _header(bits: int = 64, order: str = "<", elf_type: int = 3, machine: int | None = None
            ) -> bytes:
    """An ELF header with no tables, for the fields the check compares."""
    here = open("/proc/self/exe", "rb").read(20)
    machine = struct.unpack_from("<H", here, 18)[0] if machine is None else machine
    ident = b"\x7fELF" + bytes([1 if bits == 32 else 2, 1 if order == "<" else 2, 1]) + bytes(9)
    layout = order + ("HHIIIIIHHHHHH" if bits == 32 else "HHIQQQIHHHHHH")
    return ident + struct.pack(layout, elf_type, machine, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)


@linux_only
def test_the_elf_header_check_names_each_mismatch():
    assert elf_problem(_header(), 64, "X.so") is None
    assert elf_problem(_header(bits=32), 52, "X.so") == (
        "X.so is a 32-bit library; this Python is 64-bit")
    assert elf_problem(_header(order=">"), 64, "X.so") == (
        "X.so is big-endian; this machine is little-endian")
    assert elf_problem(_header(elf_type=2), 64, "X.so") == (
        "X.so is an executable, not a shared library")
    assert elf_problem(_header(machine=243), 64, "X.so").startswith(
        "X.so is built for RISC-V, not for this machine")
    assert elf_problem(b"\x7fELF\x02\x01", 6, "X.so") == (
        "X.so is cut short or has a damaged ELF header (6 bytes)")
    assert elf_problem(b"\x89PNG\r\n\x1a\n" + bytes(40), 48, "X.so") == (
        "X.so is not a shared library (no ELF header; it starts b'\\x89PNG\\r\\n\\x1a\\n')")
