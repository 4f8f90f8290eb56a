"""Malformed and hostile FMU archives, each derived from a good FMU with one thing wrong."""

from __future__ import annotations

import os
import stat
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
