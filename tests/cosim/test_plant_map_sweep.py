"""Sweeps over a mapped plant: plant.<name> factors use the mapped FMU's own parameter names, or
the Table I name the map gives one, and a name it has not is refused before any run."""

import shutil
from pathlib import Path

import pytest
from plant_maps import up_map

from cosim.errors import ConfigError
from cosim.sweep import run_sweep
from cosim.sweep.config import load_config

THIRD_PARTY = Path(__file__).parent / "third_party"


@pytest.fixture(scope="module")
def up_fmu(tmp_path_factory) -> Path:
    from pythonfmu.builder import FmuBuilder

    folder = tmp_path_factory.mktemp("maglev_up_sweep")
    FmuBuilder.build_FMU(THIRD_PARTY / "MagLevUpMm.py", dest=folder)
    return folder / "MagLevUpMm.fmu"


def sweep_folder(tmp_path: Path, up_fmu: Path, factor: str, paper: bool) -> Path:
    shutil.copy(up_fmu, tmp_path / up_fmu.name)
    tail = ('[parameters]\nR_coil = { value = 10.0, paper = "Rc" }\n' if paper else "")
    up_map(tmp_path, tail=tail, name="map.toml")
    path = tmp_path / "sweep.toml"
    path.write_text(f'[run]\nplant_map = "map.toml"\nstop_s = 0.2\n[scenario]\nname = "track"\n'
                    f'[factors]\n"{factor}" = [10.0, 12.0]\n')
    return path


@pytest.mark.parametrize("factor,paper", [("plant.R_coil", False), ("plant.Rc", True)])
def test_a_mapped_plants_parameter_is_swept_by_its_own_or_its_paper_name(tmp_path, up_fmu,
                                                                         factor, paper):
    path = sweep_folder(tmp_path, up_fmu, factor, paper)
    assert [f.address for f in load_config(path).factors] == ["plant.R_coil"]
    result = run_sweep(path, out_dir=tmp_path / "out", workers=1, progress=None, plot=False)
    assert [r["status"] for r in result.rows()] == ["completed", "completed"]
    # R_coil reached the FMU: at 12 Ω the design's 100 V no longer holds the current
    peaks = [r["peak_u_coil_V"] for r in result.rows()]
    assert peaks[1] > peaks[0] + 5


def test_a_name_the_mapped_fmu_has_not_is_refused_before_any_run(tmp_path, up_fmu):
    path = sweep_folder(tmp_path, up_fmu, "plant.Rc", paper=False)
    with pytest.raises(ConfigError, match=r"factors.plant.Rc: unknown plant parameter; the "
                       r"mapped FMU's are R_coil, L_leak, .*grav"):
        run_sweep(path, out_dir=tmp_path / "out", workers=1, progress=None, plot=False)
    assert not (tmp_path / "out" / "journal.jsonl").exists()


def test_a_redesign_over_a_parameter_not_named_as_in_table_i_is_refused(tmp_path, up_fmu):
    path = sweep_folder(tmp_path, up_fmu, "plant.Rc", paper=True)
    path.write_text(path.read_text() + "[controller]\nredesign = true\n")
    with pytest.raises(ConfigError, match=r"factors.plant.Rc: controller.redesign = true "
                       r"redesigns with Table I's parameters, and the FMU's R_coil"):
        load_config(path)
