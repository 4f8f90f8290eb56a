"""A run's id names everything that determines it: options, FMU bytes, plant map bytes."""

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from plant_maps import project_map

from cosim.sweep import cases, expand, parse_config, run_sweep
from cosim.sweep.journal import Journal

ROOT = Path(__file__).resolve().parents[3]
CONFIG = """\
[run]
plant = "plant.fmu"
plant_map = "map.toml"
stop_s = 0.3
[controller]
observer_gain = 20.0
[factors]
"scenario.mass_kg" = [1000.0, 1100.0]
"""


@pytest.fixture
def folder(tmp_path, fmus):
    shutil.copy(fmus.fmi2, tmp_path / "plant.fmu")
    (tmp_path / "map.toml").write_text(project_map("plant.fmu", plant='linear_model = "analytic"'))
    (tmp_path / "sweep.toml").write_text(CONFIG)
    return tmp_path


def ids(folder: Path, text: str = CONFIG) -> list[str]:
    return [c.run_id for c in expand(parse_config(text, source=folder / "sweep.toml"))]


def test_the_id_is_the_documented_recipe(folder):
    # cosim/sweep/cases.py: sha256 of {"recipe", the files' sha256, the spec's non-default
    # values} as sorted JSON, first 16 hex digits.
    def sha256(name):
        return hashlib.sha256((folder / name).read_bytes()).hexdigest()

    for mass, got in zip((1000.0, 1100.0), ids(folder), strict=True):
        identity = {"recipe": 2, "fmu": sha256("plant.fmu"), "plant_map": sha256("map.toml"),
                    "observer_gain": 20.0, "stop_s": 0.3, "scenario_options": {"mass_kg": mass}}
        expected = hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()
        assert got == expected[:16]


def test_defaults_of_recipe_2_are_unchanged():
    # A value at its default is not hashed: a changed default would silently give a journaled
    # row of the old default to a run of the new one. Changing one needs a new RECIPE.
    assert cases.RECIPE == 2
    default = cases._default_spec()
    assert {k: default[k] for k in (
        "interface", "rtol", "controller", "observer_gain", "integral_weight", "voltage_limit",
        "redesign", "scenario", "scenario_options", "step_s", "stop_s", "start_s",
        "plant_parameters")} == {
        "interface": "cs", "rtol": 1e-10, "controller": "dobc", "observer_gain": 15.0,
        "integral_weight": None, "voltage_limit": False, "redesign": False,
        "scenario": "track", "scenario_options": {}, "step_s": 1e-3, "stop_s": 5.0,
        "start_s": 0.0, "plant_parameters": {}}


def test_an_option_added_with_its_default_changes_no_id(folder, monkeypatch):
    before = ids(folder)
    base_spec = cases.base_spec
    monkeypatch.setattr(cases, "base_spec", lambda config: base_spec(config) | {"new": 1.5})
    cases._default_spec.cache_clear()
    try:
        assert ids(folder) == before
    finally:
        cases._default_spec.cache_clear()


def test_same_inputs_same_id_and_each_input_changes_it(folder, tmp_path_factory):
    first = ids(folder)
    assert ids(folder) == first and len(set(first)) == 2
    # The same run written another way, or its files elsewhere, is the same run.
    assert ids(folder, CONFIG.replace("[controller]", "[controller]\nname = \"dobc\"")) == first
    moved = tmp_path_factory.mktemp("moved")
    for name in ("plant.fmu", "map.toml", "sweep.toml"):
        shutil.copy(folder / name, moved / name)
    assert ids(moved) == first
    # Each input: an option, the plant map's bytes, the FMU's bytes.
    changed = [ids(folder, CONFIG.replace("stop_s = 0.3", "stop_s = 0.4")),
               ids(folder, CONFIG.replace("observer_gain = 20.0", "observer_gain = 21.0"))]
    with (folder / "map.toml").open("a") as f:
        f.write("[parameters]\nRc = 20.0\n")
    changed.append(ids(folder))
    with (folder / "plant.fmu").open("ab") as f:
        f.write(b"\0")  # another FMU, as far as its bytes tell
    changed.append(ids(folder))
    seen = {tuple(first)}
    for new in changed:
        assert not set(new) & set(first)
        assert tuple(new) not in seen
        seen.add(tuple(new))


def test_two_plant_files_give_two_ids(tmp_path, fmus):
    a = parse_config({"run": {"plant": str(fmus.fmi2)}})
    b = parse_config({"run": {"plant": str(fmus.fmi3)}})
    assert expand(a)[0].run_id != expand(b)[0].run_id


def test_resume_after_editing_the_map_runs_again_the_runs_it_changes(folder):
    from cosim import run

    old = run_sweep(folder / "sweep.toml", out_dir=folder / "out", workers=1, plot=False,
                    progress=None)
    with (folder / "map.toml").open("a") as f:
        f.write("[parameters]\nRc = 20.0\n")  # the plant (and its analytic design) change
    edited = subprocess.run(
        [sys.executable, "-m", "cosim", "sweep", "sweep.toml", "--out", "out", "--workers", "1",
         "--no-plot", "--resume"],
        capture_output=True, text=True, cwd=folder, timeout=300,
        env=os.environ | {"PYTHONPATH": str(ROOT)})
    assert edited.returncode == 0, edited.stderr
    assert "2 runs (2 run now, 0 from the journal)" in edited.stdout
    resumed = run_sweep(folder / "sweep.toml", out_dir=folder / "out", resume=True,
                        plot=False, progress=None)
    assert resumed.ran == 0 and resumed.resumed == 2
    # The rows resumed are those of the edited map, not the journal's older ones.
    for row, old_row in zip(resumed.rows(), old.rows(), strict=True):
        direct = run(plant_map=folder / "map.toml", plant=folder / "plant.fmu", stop_s=0.3,
                     observer_gain=20.0, scenario_options={"mass_kg": row["scenario.mass_kg"]})
        assert row["peak_gap_dev_m"] == direct.metrics["peak_gap_dev_m"]
        assert row["peak_gap_dev_m"] != old_row["peak_gap_dev_m"]
    assert len(Journal(folder / "out").read()) == 4  # old and new rows, each under its own id
