"""A sweep over a plant given by a plant map: the map's plant, linear model and gains are used."""

import pytest
from plant_maps import project_map

from cosim import run
from cosim.sweep import run_sweep


def analytic_map(fmu) -> str:
    return project_map(fmu, plant='linear_model = "analytic"', tail="[parameters]\nRc = 11.0\n")


SWEEP = """\
[run]
plant_map = "map.toml"
stop_s = 0.3
[scenario]
name = "track"
[factors]
"scenario.mass_kg" = [1000.0, 1100.0]
"""


def test_sweep_runs_the_mapped_plant_with_the_maps_design(tmp_path, fmus):
    (tmp_path / "map.toml").write_text(analytic_map(fmus.fmi2))
    (tmp_path / "sweep.toml").write_text(SWEEP)
    result = run_sweep(tmp_path / "sweep.toml", out_dir=tmp_path / "out", workers=1,
                       progress=None, plot=False)
    rows = result.rows()
    assert [r["status"] for r in rows] == ["completed", "completed"]
    direct = run(plant_map=tmp_path / "map.toml", scenario="track", stop_s=0.3,
                 scenario_options={"mass_kg": 1100.0})
    # The map's [parameters] (Rc = 11) reach both the FMU and the analytic design, as in `run`.
    assert direct.config["design_parameters"]["Rc"] == 11.0
    for key, value in direct.metrics.items():
        assert rows[1][key] == pytest.approx(value, rel=0, abs=0), key


def test_redesign_of_a_plant_with_its_own_matrices_is_refused(tmp_path, fmus):
    from cosim.errors import ConfigError

    map_text = analytic_map(fmus.fmi2).replace('linear_model = "analytic"',
                                                 'linear_model = "fmu"')
    (tmp_path / "map.toml").write_text(map_text)
    (tmp_path / "sweep.toml").write_text(SWEEP + "[controller]\nredesign = true\n")
    with pytest.raises(ConfigError, match="redesign = true designs from the paper's analytic"):
        run_sweep(tmp_path / "sweep.toml", out_dir=tmp_path / "out", workers=1,
                  progress=None, plot=False)
