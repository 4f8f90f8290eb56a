"""Checks on an FMU archive before anything is extracted or loaded from it.

An FMU is a ZIP file from wherever the user got it; `check_fmu_archive` rejects, with one
message naming the file, the problem and the fix:

| problem                                         | limit or rule                                 |
|-------------------------------------------------|-----------------------------------------------|
| not a ZIP file, truncated, bad CRC              | every entry is read through once              |
| entry escaping the folder                        | no absolute path, drive, backslash or `..`    |
| symbolic link or device entry                    | regular files and folders only                |
| zip bomb                                         | `MAX_RATIO` per entry, `MAX_UNPACKED_BYTES`   |
| modelDescription.xml missing, not XML, with DTD | root `fmiModelDescription`, no `<!DOCTYPE`    |
| FMI version or interface not supported           | FMI 2.x or 3.x, the requested cs / me         |
| no binary for this platform                      | `binaries/<platform>/<modelIdentifier>.so`    |

`safe_extract` runs the check, then extracts into a fresh temporary folder, counting the bytes
actually written (a header can lie about sizes). FMPy's own `extract` rejects backslashes,
drives and leading slashes, and Python's zipfile drops `..` components and writes symbolic
links as plain files, so nothing escapes there either; but neither limits the size.
"""

from __future__ import annotations

import os
import shutil
import stat
import tempfile
import zipfile
from pathlib import Path, PurePosixPath
from xml.etree import ElementTree as ET

from cosim.errors import PlantError

MAX_UNPACKED_BYTES = 1 << 30  # 1 GiB: far above any plant FMU (ours is ~100 kB)
MAX_RATIO = 200  # unpacked/packed per entry; shared libraries and XML compress ~3-10x
RATIO_MIN_BYTES = 1 << 20  # small entries may compress better (a page of zeros, say)
MAX_ENTRIES = 10_000
MAX_DESCRIPTION_BYTES = 64 << 20
_CHUNK = 1 << 20

_INTERFACE_TAGS = {"cs": ("CoSimulation", "Co-Simulation"),
                   "me": ("ModelExchange", "Model Exchange")}


def check_fmu_archive(path: str | os.PathLike, kind: str = "cs") -> None:
    """Raise PlantError unless `path` is an FMU that is safe to extract and has a binary of
    interface `kind` ("cs" or "me") for this platform."""
    description, names = check_archive_safety(path)
    _check_description(description, names, Path(path).name, kind)


def check_archive_safety(path: str | os.PathLike) -> tuple[ET.Element, set[str]]:
    """Raise PlantError unless `path` is a ZIP archive that is safe to read and extract, with a
    well-formed model description; returns that description's root and the entry names."""
    path = Path(path)
    name = path.name
    if not path.is_file():
        raise PlantError(f"plant FMU {path} does not exist or is not a file: check the path")
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            _check_entries(infos, name)
            _read_through(zf, infos, name)
            description = _model_description(zf, name)
    except zipfile.BadZipFile as e:
        raise PlantError(f"{name} is not a readable FMU (an FMU is a ZIP archive; this one is "
                         f"not, or is truncated or corrupt: {e}): download or build it again"
                         ) from None
    except (OSError, EOFError, NotImplementedError, RuntimeError) as e:
        raise PlantError(f"{name} cannot be read as a ZIP archive ({e}): download or build it "
                         "again") from None
    return description, {i.filename for i in infos}


def safe_extract(path: str | os.PathLike, kind: str = "cs") -> Path:
    """Check the archive, extract it into a fresh temporary folder and return that folder."""
    check_fmu_archive(path, kind)
    root = Path(tempfile.mkdtemp(prefix="maglev-fmu-"))
    written = 0
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                target = root.joinpath(*PurePosixPath(info.filename).parts)
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "xb") as dst:
                    while chunk := src.read(_CHUNK):
                        written += len(chunk)
                        if written > MAX_UNPACKED_BYTES:
                            raise PlantError(_too_big(Path(path).name))
                        dst.write(chunk)
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise
    return root


# -- the checks ---------------------------------------------------------------------------

def _check_entries(infos: list[zipfile.ZipInfo], name: str) -> None:
    if len(infos) > MAX_ENTRIES:
        raise PlantError(f"{name} has {len(infos)} entries, more than {MAX_ENTRIES}: "
                         "it is not a plant FMU")
    total = 0
    for info in infos:
        entry = info.filename
        parts = PurePosixPath(entry).parts
        if (entry.startswith("/") or "\\" in entry or ":" in entry or ".." in parts
                or not parts):
            raise PlantError(f"{name}: entry {entry!r} would be written outside the extraction "
                             "folder (absolute path, drive or '..'): refusing to extract it")
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise PlantError(f"{name}: entry {entry!r} is a symbolic link; FMUs contain only "
                             "files and folders: refusing to extract it")
        if stat.S_IFMT(mode) and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):  # 0: unset
            raise PlantError(f"{name}: entry {entry!r} is not a regular file or folder "
                             f"(mode {oct(mode)}): refusing to extract it")
        if info.file_size > RATIO_MIN_BYTES and (
                info.file_size > MAX_RATIO * max(info.compress_size, 1)):
            raise PlantError(
                f"{name}: entry {entry!r} unpacks {info.compress_size} bytes into "
                f"{info.file_size} (more than {MAX_RATIO}:1): a zip bomb, refusing to extract it")
        total += info.file_size
        if total > MAX_UNPACKED_BYTES:
            raise PlantError(_too_big(name))


def _read_through(zf: zipfile.ZipFile, infos: list[zipfile.ZipInfo], name: str) -> None:
    """Decompress every entry once: catches truncation and bad CRCs, and sizes that lie."""
    total = 0
    for info in infos:
        with zf.open(info) as f:
            while chunk := f.read(_CHUNK):
                total += len(chunk)
                if total > MAX_UNPACKED_BYTES:
                    raise PlantError(_too_big(name))


def _too_big(name: str) -> str:
    return (f"{name} unpacks to more than {MAX_UNPACKED_BYTES >> 20} MiB: a zip bomb or not a "
            "plant FMU, refusing to extract it")


def _model_description(zf: zipfile.ZipFile, name: str) -> ET.Element:
    try:
        info = zf.getinfo("modelDescription.xml")
    except KeyError:
        raise PlantError(f"{name} has no modelDescription.xml at its top level: it is not an FMU "
                         "(or was zipped with an extra folder around it)") from None
    if info.file_size > MAX_DESCRIPTION_BYTES:
        raise PlantError(f"{name}: modelDescription.xml is {info.file_size} bytes, more than "
                         f"{MAX_DESCRIPTION_BYTES >> 20} MiB")
    text = zf.read(info)
    if b"<!DOCTYPE" in text or b"<!ENTITY" in text:  # entity expansion: the "billion laughs"
        raise PlantError(f"{name}: modelDescription.xml declares a DTD or entities, which FMI "
                         "does not use: refusing to parse it")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as e:
        raise PlantError(f"{name}: modelDescription.xml is not well-formed XML ({e})") from None
    if root.tag != "fmiModelDescription":
        raise PlantError(f"{name}: modelDescription.xml has root element <{root.tag}>, not "
                         "<fmiModelDescription>: it is not an FMU model description")
    return root


def _check_description(root: ET.Element, entries: set[str], name: str, kind: str) -> None:
    import fmpy

    version = root.get("fmiVersion", "")
    if not (version.startswith("2.") or version.startswith("3.")):
        raise PlantError(f"{name} is FMI {version or '(no fmiVersion)'}; only FMI 2 and 3 are "
                         "supported: export the model as FMI 2.0 or 3.0")
    if kind not in _INTERFACE_TAGS:
        raise PlantError(f"unknown interface {kind!r}: use one of {', '.join(_INTERFACE_TAGS)}")
    tag, label = _INTERFACE_TAGS[kind]
    element = root.find(tag)
    if element is None:
        others = [k for k, (t, _) in _INTERFACE_TAGS.items() if root.find(t) is not None]
        hint = f"run it with --interface {others[0]}" if others else "it declares neither"
        raise PlantError(f"{name} has no {label} interface: {hint}")
    identifier = element.get("modelIdentifier", "")
    if not identifier or "/" in identifier or "\\" in identifier or identifier.startswith("."):
        raise PlantError(f"{name}: {tag} has no valid modelIdentifier ({identifier!r})")
    platform = fmpy.platform if version.startswith("2.") else fmpy.platform_tuple
    library = f"binaries/{platform}/{identifier}{fmpy.sharedLibraryExtension}"
    if library not in entries:
        platforms = sorted({e.split("/")[1] for e in entries
                            if e.startswith("binaries/") and e.count("/") >= 2})
        has = f"it has binaries for {', '.join(platforms)}" if platforms else "it has no binaries"
        fix = (f"; it has sources/: compile them with `fmpy compile {name}`"
               if any(e.startswith("sources/") for e in entries) else "")
        raise PlantError(f"{name} has no binary for this platform ({library}); {has}{fix}")


__all__ = ["MAX_RATIO", "MAX_UNPACKED_BYTES", "check_fmu_archive", "safe_extract"]
