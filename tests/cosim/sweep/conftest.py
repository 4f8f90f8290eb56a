"""Small sweeps for the tests: short runs (0.3 s of a 1 ms loop take ~10 ms each)."""

import pytest

SMALL = """
[run]
stop_s = 0.3

[scenario]
name = "track"

[factors]
"scenario.mass_kg" = [1000.0, 1600.0]
"controller.name" = ["dobc", "lqr"]
"plant.Rc" = {distribution = "uniform", low = 8.0, high = 12.0}

[sampling]
count = 2
seed = 7
"""


@pytest.fixture
def small_config(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SMALL)
    return path
