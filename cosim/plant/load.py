"""Whether a plant FMU's binary loads here: its ELF header, then a real load in a child process.

The archive and model description checks (cosim.plant.archive, cosim.plant.check) cannot see
that the shared library is for another machine, empty, a text file, or refuses the model
description's GUID; the dynamic loader then reports some of these misleadingly (a library for
another machine is "cannot open shared object file: No such file or directory") and names a
temporary folder that is gone by the time the user reads it. So:

- `library_problem` reads the library's ELF header (its first bytes, kept when the archive is
  read through, cosim.plant.archive; Linux; a few fixed fields, see elf(5)) and names what is
  wrong with it: empty, not ELF (text or other bytes), 32/64-bit, byte order, machine, not a
  shared object. `description_problem` uses it, so `run` and `check-plant` both refuse such a
  binary before extracting anything.
- `load_in_child` opens the plant in a child process (cosim.plant.isolated, the same `FmuPlant`
  a run uses): the library is loaded and instantiated, so a GUID the binary rejects, a missing
  symbol or dependency, or a crash in instantiate is reported, with the FMU's own log, and
  cannot take the checker down. It detects a wrong GUID only if the FMU checks it (FMI asks it
  to; the project's plant does, and says so in its log): FMPy passes the model description's
  GUID on and does not compare it with anything.
- `load_error_message` phrases a failed load with the file's name in the archive.
"""

from __future__ import annotations

import os
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.errors import CosimError
from cosim.plant.roles import PlantInterface

if TYPE_CHECKING:  # archive.py imports this module
    from cosim.plant.archive import FmuArchive

# e_machine values (elf(5), the System V ABI registry) of the machines FMUs are built for
_MACHINES = {3: "x86 (32-bit)", 8: "MIPS", 20: "PowerPC", 21: "PowerPC 64", 22: "IBM S/390",
             40: "ARM (32-bit)", 62: "x86-64", 183: "AArch64", 243: "RISC-V", 258: "LoongArch"}
_ELF_TYPES = {0: "an ELF file of no type", 1: "a relocatable object file (.o)",
              2: "an executable", 4: "a core dump"}
_SHARED_OBJECT = 3  # ET_DYN
_PT_LOAD = 1
# after e_ident (16 bytes): e_type, e_machine, e_version, e_entry, e_phoff, e_shoff, e_flags,
# e_ehsize, e_phentsize, e_phnum, e_shentsize, e_shnum, e_shstrndx
_HEADER = {32: "HHIIIIIHHHHHH", 64: "HHIQQQIHHHHHH"}
# a program header up to p_filesz: (p_type, p_offset, p_filesz) are fields 0, 1 or 2, and 5 or 4
_SEGMENT = {32: ("IIIII", 1, 4), 64: ("IIQQQQ", 2, 5)}
HEAD_BYTES = 4096  # the ELF header and, in the usual layout, the program headers after it


@dataclass(frozen=True)
class _ElfIdentity:
    bits: int
    byte_order: str
    elf_type: int
    machine: int
    extent: int  # the bytes the file must have for the tables and segments its headers name


def _identity(head: bytes) -> _ElfIdentity | None:
    """The ELF header fields of `head`; None if it is not a complete ELF header."""
    if len(head) < 16 or head[:4] != b"\x7fELF" or head[4] not in (1, 2) or head[5] not in (1, 2):
        return None
    bits, order = (32, 64)[head[4] - 1], "<>"[head[5] - 1]
    layout = order + _HEADER[bits]
    if len(head) < 16 + struct.calcsize(layout):
        return None
    (elf_type, machine, _, _, phoff, shoff, _, _, phentsize, phnum, shentsize, shnum,
     _) = struct.unpack_from(layout, head, 16)
    ends = [phoff + phnum * phentsize]
    if shoff:  # e_shnum 0 with a table: more sections than fit, counted in section 0
        ends.append(shoff + max(shnum, 1) * shentsize)
    segment, offset_at, size_at = _SEGMENT[bits]
    if phoff + phnum * phentsize <= len(head) and phentsize >= struct.calcsize(segment):
        for i in range(phnum):
            fields = struct.unpack_from(order + segment, head, phoff + i * phentsize)
            if fields[0] == _PT_LOAD:
                ends.append(fields[offset_at] + fields[size_at])
    return _ElfIdentity(bits, "little" if order == "<" else "big", elf_type, machine, max(ends))


def _this_machine() -> _ElfIdentity | None:
    """The running interpreter's own ELF identity: what a library must match to load in it."""
    for exe in ("/proc/self/exe", sys.executable):
        try:
            with open(exe, "rb") as f:
                found = _identity(f.read(64))
        except OSError:
            continue
        if found is not None:
            return found
    return None


def _machine_name(machine: int) -> str:
    return _MACHINES.get(machine, f"machine type {machine}")


def elf_problem(head: bytes, size: int, what: str) -> str | None:
    """What makes a library unloadable here, from its first bytes `head` (HEAD_BYTES of them,
    or all) and its size; `what` names it in the message. None if its header fits."""
    if not size:
        return f"{what} is an empty file, not a shared library"
    found = _identity(head)
    if found is None:
        if head[:4] == b"\x7fELF":
            return f"{what} is cut short or has a damaged ELF header ({size} bytes)"
        sample = head[:24]
        text = sample.decode("utf-8", "ignore")  # a character cut at the end is dropped
        if len(text.encode()) >= len(sample) - 3 and all(
                c.isprintable() or c in "\t\r\n" for c in text):
            return f"{what} is a text file (it starts {text.strip()[:20]!r}), not a shared library"
        return f"{what} is not a shared library (no ELF header; it starts {sample[:8]!r})"
    here = _this_machine()
    if here is not None:
        if found.bits != here.bits:
            return f"{what} is a {found.bits}-bit library; this Python is {here.bits}-bit"
        if found.byte_order != here.byte_order:
            return f"{what} is {found.byte_order}-endian; this machine is {here.byte_order}-endian"
        if found.machine != here.machine:
            return (f"{what} is built for {_machine_name(found.machine)}, not for this "
                    f"machine ({_machine_name(here.machine)})")
    if found.elf_type != _SHARED_OBJECT:
        kind = _ELF_TYPES.get(found.elf_type, f"an ELF file of type {found.elf_type}")
        return f"{what} is {kind}, not a shared library"
    if size < found.extent:  # the dynamic loader may die of SIGBUS mapping what is not there
        return (f"{what} is cut short: {size} bytes, but its ELF headers describe "
                f"{found.extent}")
    return None


def library_problem(head: bytes, size: int, fmu_name: str, entry: str,
                    has_sources: bool) -> str | None:
    """Why the shared library `entry` of an archive (its first HEAD_BYTES `head`, its `size`)
    cannot be loaded on this machine, from its ELF header, with the fix; None if it may (or if
    this is not Linux). `has_sources`: the FMU has sources/ to rebuild it from."""
    import fmpy

    if fmpy.system != "linux":  # Mach-O and PE binaries: the loader's own message is clear
        return None
    what = f"{fmu_name}: {entry}"
    if head.startswith(b"version https://git-lfs"):  # an FMU kept in Git without LFS installed
        return (f"{what} is a Git LFS pointer (a text file), not the shared library it stands "
                "for: fetch it with `git lfs pull` where the FMU came from")
    problem = elf_problem(head, size, what)
    if problem is None:
        return None
    fix = (f"rebuild it for this machine (fmpy compile {fmu_name})" if has_sources
           else f"export the FMU for this platform ({fmpy.platform}) from its tool")
    return f"{problem}: it cannot be loaded here; {fix}"


def load_error_message(fmu: Path, unzipdir: str, md, kind: str, error: Exception,
                       log_tail: str) -> str:
    """A failed load or instantiate, naming the library by its path in the archive (the
    extraction folder is deleted before anyone reads the message) and quoting the FMU's log."""
    prefix = str(unzipdir).rstrip(os.sep) + os.sep
    detail = str(error).replace(prefix, "")
    said = f"; the FMU said:\n{log_tail}" if log_tail else ""
    if detail.startswith("Failed to instantiate"):
        if md.fmiVersion.startswith("2."):
            function = "fmi2Instantiate"
        else:
            function = ("fmi3InstantiateCoSimulation" if kind == "cs"
                        else "fmi3InstantiateModelExchange")
        return (f"{fmu.name}: {function} returned NULL: the FMU refused to instantiate"
                + (said or " and logged nothing (a binary that does not match the model "
                   "description's guid is a common cause)"))
    return f"cannot load {fmu.name}: {detail}{said}"


@dataclass
class LoadCheck:
    """The outcome of loading and instantiating a plant in a child process."""

    problem: str | None = None
    log: list[str] = field(default_factory=list)


def load_in_child(fmu: str | os.PathLike | FmuArchive, interface: PlantInterface, kind: str,
                  instance_name: str = "plant", timeout_s: float | None = None) -> LoadCheck:
    """Open the plant as a run would (FmuPlant: extract, load the library, instantiate) in a
    child process, then close it; a crash, hang or refusal there is the problem reported."""
    from cosim.plant.isolated import DEFAULT_TIMEOUT_S, IsolatedPlant

    try:
        plant = IsolatedPlant(fmu, interface, kind=kind, instance_name=instance_name,
                              timeout_s=timeout_s or DEFAULT_TIMEOUT_S)
    except CosimError as e:
        return LoadCheck(problem=str(e))
    with plant:
        return LoadCheck(log=list(plant.log.messages))


__all__ = ["LoadCheck", "elf_problem", "library_problem", "load_error_message", "load_in_child"]
