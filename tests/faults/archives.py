"""Malformed and hostile FMU archives, each derived from a good FMU with one thing wrong."""

from __future__ import annotations

import os
import re
import stat
import struct
import zipfile
from collections.abc import Callable
from pathlib import Path

DESCRIPTION = "modelDescription.xml"


def _rewrite(good: Path, out: Path, change: Callable[[str, bytes], bytes | None],
             extra: dict[str, bytes] | None = None) -> Path:
    """Copy `good` to `out`; change(name, data) returns the new data, or None to drop it."""
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            data = change(info.filename, src.read(info))
            if data is not None:
                dst.writestr(info, data)
        for name, data in (extra or {}).items():
            dst.writestr(name, data)
    return out


def _keep(name: str, data: bytes) -> bytes:
    return data


def not_a_zip(good: Path, out: Path) -> Path:
    out.write_text("<html>404 Not Found</html>\n")
    return out


def truncated(good: Path, out: Path) -> Path:
    data = good.read_bytes()
    out.write_bytes(data[: len(data) // 2])
    return out


def absolute_entry(good: Path, out: Path) -> Path:
    return _rewrite(good, out, _keep, {"/tmp/maglev-evil.txt": b"pwned"})


def dotdot_entry(good: Path, out: Path) -> Path:
    return _rewrite(good, out, _keep, {"binaries/../../maglev-evil.txt": b"pwned"})


def symlink_entry(good: Path, out: Path) -> Path:
    _rewrite(good, out, _keep)
    info = zipfile.ZipInfo("resources/passwd")
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    with zipfile.ZipFile(out, "a") as zf:
        zf.writestr(info, "/etc/passwd")
    return out


def zip_bomb(good: Path, out: Path) -> Path:
    """64 MiB of zeros deflate to ~64 kB (about 1000:1)."""
    return _rewrite(good, out, _keep, {"resources/zeros.bin": bytes(64 << 20)})


def incompressible(good: Path, out: Path, size_bytes: int) -> Path:
    """Random bytes: the ratio is ~1, only the absolute cap can stop it."""
    return _rewrite(good, out, _keep, {"resources/noise.bin": os.urandom(size_bytes)})


def no_description(good: Path, out: Path) -> Path:
    return _rewrite(good, out, lambda n, d: None if n == DESCRIPTION else d)


def invalid_xml(good: Path, out: Path) -> Path:
    return _rewrite(good, out, lambda n, d: d[: len(d) // 2] if n == DESCRIPTION else d)


def wrong_root(good: Path, out: Path) -> Path:
    return _rewrite(good, out, lambda n, d: b"<html><body/></html>" if n == DESCRIPTION else d)


def entity_expansion(good: Path, out: Path) -> Path:
    laughs = (b'<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">'
              b'<!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">]>\n'
              b'<fmiModelDescription fmiVersion="2.0" modelName="&lol2;"/>')
    return _rewrite(good, out, lambda n, d: laughs if n == DESCRIPTION else d)


def entity_in_utf16(good: Path, out: Path) -> Path:
    """The good description re-encoded as UTF-16 (with its BOM) with an internal entity used in
    an attribute: the bytes `<!ENTITY` appear nowhere in the file."""
    def change(name: str, data: bytes) -> bytes:
        if name != DESCRIPTION:
            return data
        text = data.decode("utf-8")
        body = text[text.index("<fmiModelDescription"):]
        body = re.sub(r'description="[^"]*"', 'description="&pwn;"', body, count=1)
        if "&pwn;" not in body:
            body = body.replace("<fmiModelDescription", '<fmiModelDescription '
                                'description="&pwn;"', 1)
        doc = ('<?xml version="1.0" encoding="UTF-16"?>\n'
               '<!DOCTYPE fmiModelDescription [<!ENTITY pwn "expanded">]>\n' + body)
        return doc.encode("utf-16")
    return _rewrite(good, out, change)


def fmi_version(good: Path, out: Path, version: str) -> Path:
    return _rewrite(good, out, lambda n, d: d.replace(b'fmiVersion="2.0"',
                                                      f'fmiVersion="{version}"'.encode())
                    if n == DESCRIPTION else d)


def no_binary(good: Path, out: Path, keep_sources: bool = True) -> Path:
    """The binaries removed (a source-only FMU, or none at all without keep_sources)."""
    return _rewrite(good, out, lambda n, d: None if n.startswith("binaries/") or (
        not keep_sources and n.startswith("sources/")) else d)


def other_platform_only(good: Path, out: Path) -> Path:
    def change(name: str, data: bytes) -> bytes | None:
        return None if name.startswith("binaries/") or name.startswith("sources/") else data
    return _rewrite(good, out, change, {"binaries/win64/MaglevFaults.dll": b"MZ"})


# -- shared libraries that cannot be loaded (the archive and its XML are fine) ---------------

def _is_library(name: str) -> bool:
    return name.startswith("binaries/") and name.endswith((".so", ".dylib", ".dll"))


def replaced_library(good: Path, out: Path, change: Callable[[bytes], bytes]) -> Path:
    """Every shared library of `good` replaced by change(its bytes)."""
    return _rewrite(good, out, lambda n, d: change(d) if _is_library(n) else d)


def empty_library(good: Path, out: Path) -> Path:
    return replaced_library(good, out, lambda data: b"")


def text_library(good: Path, out: Path) -> Path:
    return replaced_library(good, out, lambda data: b"#!/bin/sh\necho not a library\n")


def lfs_pointer_library(good: Path, out: Path) -> Path:
    """What a repository checked out without Git LFS holds instead of the binary."""
    return replaced_library(good, out, lambda data: (
        b"version https://git-lfs.github.com/spec/v1\n"
        b"oid sha256:4d7a214614ab2935c943f9e0ff69d22eadbb8f32b1258daaa5e2ca24d1a8b4b2\n"
        b"size 35528\n"))


def truncated_library(good: Path, out: Path) -> Path:
    """The first 4 KiB of the library: a valid ELF header whose segments are missing (the
    dynamic loader dies of SIGBUS mapping them)."""
    return replaced_library(good, out, lambda data: data[:4096])


def other_machine_library(good: Path, out: Path) -> Path:
    """e_machine patched (ELF header offset 18) to a machine this one is not: AArch64 on any
    other, x86-64 on AArch64."""
    def change(data: bytes) -> bytes:
        order = "<" if data[5] == 1 else ">"
        machine = struct.unpack_from(f"{order}H", data, 18)[0]
        other = 62 if machine == 183 else 183
        return data[:18] + struct.pack(f"{order}H", other) + data[20:]
    return replaced_library(good, out, change)


def wrong_guid(good: Path, out: Path, guid: str = "{00000000-0000-0000-0000-000000000000}"
               ) -> Path:
    """modelDescription.xml with another guid than the one its binary was built with."""
    def change(name: str, data: bytes) -> bytes:
        if name != DESCRIPTION:
            return data
        changed, n = re.subn(rb'guid="[^"]*"', f'guid="{guid}"'.encode(), data, count=1)
        assert n == 1, "no guid attribute in the model description"
        return changed
    return _rewrite(good, out, change)
