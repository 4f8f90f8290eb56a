"""Plant maps a hostile or careless user writes, through the command line as a subprocess
(where a traceback would be printed): each is one line naming the map's line."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from plant_maps import project_map

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _written(tmp_path: Path, text: str | bytes) -> Path:
    path = tmp_path / "map.toml"
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


@pytest.mark.parametrize("edit, said", [
    ({"gap": '{ name = "G", scale = nan }'}, "line 9: scale of the gap role must be a finite"),
    ({"gap": '{ name = "G", offset = -inf }'}, "line 9: offset of the gap role must be a finite"),
    ({"tail": "[operating_point]\ngap = nan"}, "line 13: gap must be a finite number"),
])
def test_non_finite_numbers_in_a_map_are_refused_at_their_line(tmp_path, fmus, edit, said):
    plant_map = _written(tmp_path, project_map(fmus.fmi2, **edit))
    for command in (["check-plant", str(plant_map)],
                    ["run", "--plant-map", str(plant_map), "--stop", "0.05", "--no-plot",
                     "--out", str(tmp_path / "out")]):
        done = cli(*command)
        assert done.returncode == 2, done.stderr
        assert said in done.stderr and len(done.stderr.splitlines()) == 1, done.stderr


def test_a_map_that_is_not_utf8_is_one_line(tmp_path, fmus):
    text = project_map(fmus.fmi2).encode()
    plant_map = _written(tmp_path, text.replace(b'"V_coil"', b'"V_co\xefl"'))
    done = cli("check-plant", str(plant_map))
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "maglev-cosim check-plant: error: map.toml is not valid TOML: byte 0xef at line 5 is "
        "not UTF-8 (a TOML file is UTF-8 text): save it as UTF-8")
