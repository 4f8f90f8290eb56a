"""Writing a run to disk: result.csv, summary.json and figures, each written atomically."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np
from fmpy.util import write_csv

from cosim.errors import ConfigError


def prepare_dir(out_dir: Path) -> Path:
    """Create the output folder, or say clearly why it cannot be written."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out_dir, prefix=".write-test-", delete=True)
        probe.close()
    except OSError as e:
        raise ConfigError(f"cannot write to output folder {out_dir}: {e.strerror or e}") from e
    return out_dir


def _atomic(path: Path, write) -> None:
    """Write through a temporary file in the same folder, then rename: never a half file."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp makes it private; results are meant to be shared
    try:
        write(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_result_csv(path: Path, columns: tuple[str, ...], data: np.ndarray) -> None:
    """The FMI cross-check CSV layout (quoted header, time first) via fmpy.util.write_csv."""
    table = np.rec.fromarrays(data.T, names=list(columns)) if len(data) else np.zeros(
        0, dtype=[(c, float) for c in columns])
    _atomic(path, lambda tmp: write_csv(tmp, table))


def write_json(path: Path, content: dict) -> None:
    _atomic(path, lambda tmp: tmp.write_text(json.dumps(content, indent=2) + "\n"))


def write_run(result, out_dir: Path, plot: bool = True) -> list[Path]:
    """result.csv, summary.json and (unless plot=False) the four time-series figures."""
    prepare_dir(out_dir)
    traj = result.trajectory
    csv_path, json_path = out_dir / "result.csv", out_dir / "summary.json"
    write_result_csv(csv_path, traj.columns, traj.data)
    write_json(json_path, result.summary())
    files = [csv_path, json_path]
    if plot and len(traj.data):
        from cosim.plots import plot_run

        files += plot_run(result, out_dir)
    result.files = files
    return files
