"""The numerical linearisation takes an FMU's directional derivatives where it provides them, says
so (in the linear model's source, hence summary.json), falls back to central differences where it
does not, and refuses directional derivatives that disagree with the FMU's own equations."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from plant_maps import project_map

import fmu.source_fmu as source_fmu
from controllers.linear_model import paper_model
from cosim.errors import PlantError
from cosim.plant.linearise import linearise_fmu
from cosim.plant.roles import own_plant_interface
from fmu import FmuPaths, build_fmus
from fmu.parameters import PAPER

ROOT = Path(__file__).resolve().parents[2]


def without_directional_derivatives(path: Path, out: Path) -> Path:
    """A copy of the FMU whose model description no longer declares directional derivatives."""
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb'(providesDirectionalDerivatives?)="true"', rb'\1="false"', data)
            dst.writestr(item, data)
    return out


@pytest.mark.parametrize("version", (2, 3))
def test_the_own_fmu_is_linearised_by_its_directional_derivatives(fmus: FmuPaths, version: int):
    model = linearise_fmu(fmus.for_version(version), own_plant_interface(PAPER), PAPER.Ms)
    assert model.source == "fmu (Model Exchange, directional derivatives)"
    analytic = paper_model(PAPER)
    for name in ("A", "Bu", "Bd"):
        # exact to rounding (measured 1.8e-16 of the largest entry); central differences are
        # 1e5 times further off (measured 4e-11), so this cannot pass on them
        expected = getattr(analytic, name)
        np.testing.assert_allclose(getattr(model, name), expected, rtol=0,
                                   atol=1e-14 * np.abs(expected).max())


@pytest.mark.parametrize("version", (2, 3))
def test_an_fmu_without_them_is_linearised_by_central_differences(fmus: FmuPaths,
                                                                  tmp_path: Path, version: int):
    path = without_directional_derivatives(fmus.for_version(version), tmp_path / "plain.fmu")
    model = linearise_fmu(path, own_plant_interface(PAPER), PAPER.Ms)
    assert model.source == "fmu (Model Exchange, central differences)"
    analytic = paper_model(PAPER)
    for name in ("A", "Bu", "Bd"):  # measured 4e-11 of the largest entry
        expected = getattr(analytic, name)
        np.testing.assert_allclose(getattr(model, name), expected, rtol=0,
                                   atol=1e-9 * np.abs(expected).max())


def test_a_wrong_jacobian_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    # the plant with one partial derivative wrong by a factor 2: dder(I)/dV_coil = 2/L
    model_dir = tmp_path / "model"
    shutil.copytree(source_fmu.MODEL_DIR, model_dir)
    model_c = model_dir / "model.c"
    text = model_c.read_text()
    assert text.count("1 / L, e / L, 0);") == 1
    model_c.write_text(text.replace("1 / L, e / L, 0);", "2 / L, e / L, 0);"))
    monkeypatch.setattr(source_fmu, "MODEL_DIR", model_dir)
    wrong = build_fmus(tmp_path / "out")
    with pytest.raises(PlantError, match="disagree with central differences") as error:
        linearise_fmu(wrong.fmi2, own_plant_interface(PAPER), PAPER.Ms)
    assert "∂f/∂u" in str(error.value) and "give [linear_model] matrices" in str(error.value)


def test_summary_json_names_the_method(fmus: FmuPaths, tmp_path: Path):
    plant_map = tmp_path / "own.toml"
    plant_map.write_text(project_map(fmus.fmi2, plant='linear_model = "fmu"'))
    out = tmp_path / "run"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", "cosim", "run", "--plant-map", str(plant_map),
                    "--scenario", "none", "--stop", "0.05", "--no-plot", "--out", str(out)],
                   check=True, capture_output=True, env=env)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["options"]["linear_model"] == "fmu (Model Exchange, directional derivatives)"
