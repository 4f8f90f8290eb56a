"""Fuzzing plant maps against the project's real FMU: whatever a user writes, the answer is a map
(its roles resolved, its behaviour checked, a finite linear model) or problems that name the map;
never another exception, and from the command line never a traceback."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from cosim.errors import CosimError
from cosim.plant.check import inspect_plant
from cosim.plant.map import load_plant_map
from cosim.plant.preflight import preflight

SECTIONS = ["plant", "inputs", "outputs", "operating_point", "parameters", "linear_model",
            "output", "extra"]
KEYS = ["fmu", "interface", "linear_model", "isolate", "timeout_s", "voltage", "rail_velocity",
        "mass", "gap", "current", "velocity", "Rc", "Lc", "A", "Bu", "Bd", "C", "name", "scale",
        "unit", "offset", "value", "paper", "typo"]
# the FMU's own variable names and units, so that mutations reach role and unit resolution and
# the behavioural check (a real variable under the wrong role, a wrong unit, scale or sign)
FMU_NAMES = ["G", "I", "Z_dot", "V_coil", "zt_dot", "M", "F", "B", "Z_ddot", "Rc", "Kf", "rtol",
             "der(I)", "time",
             # MagLevUpMm's (tests/cosim/third_party), which declares no units: the map's count
             "coil_kV", "w_rail_up", "load_t", "gap_mm", "current_mA", "v_up", "R_coil"]
SCALARS = st.one_of(
    st.text(alphabet="abcdefGIV_z0.m/s ", max_size=8), st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.sampled_from(["cs", "me", "fmu", "auto", "analytic", "identify", "mm", "m", "V", "kV",
                     "mA", "N", "t", "lb", "m/s", "Rc", *FMU_NAMES]),
    st.sampled_from([-1.0, 1e-3, 1e3, 1.01, 0.0]),
)
# what a user might plausibly write: a real variable, unit or scale in the wrong place
PLAUSIBLE = st.one_of(
    st.sampled_from(FMU_NAMES), st.sampled_from(["m", "mm", "kV", "mA", "t", "lb", "N", "V"]),
    st.sampled_from([-1.0, 1e-3, 1e3, 1.01, 0.5]), st.sampled_from(["fmu", "identify", "me"]),
    st.dictionaries(st.sampled_from(["name", "scale", "unit"]),
                    st.sampled_from([*FMU_NAMES, -1.0, 1e3, "mm", "kV"]), min_size=1, max_size=3),
)
# a role as a user might map it: one of the FMU's variables, with or without a unit and scale
ROLE_CHANGES = {
    "scale": st.sampled_from([-1.0, 1e-3, 1e3, 1.01, 2.0]),
    "unit": st.sampled_from(["m", "mm", "kV", "mV", "mA", "t", "lb", "N", "V", "m/s"]),
    "offset": st.sampled_from([0.001, -1.0]),
}
ROLE_VALUES = st.one_of(
    st.sampled_from(FMU_NAMES),
    st.fixed_dictionaries({"name": st.sampled_from(FMU_NAMES)}, optional=ROLE_CHANGES),
)
VALUES = st.one_of(
    SCALARS, st.lists(st.floats(-10, 10), max_size=4),
    st.lists(st.lists(st.floats(-10, 10), max_size=3), max_size=3),
    st.dictionaries(st.sampled_from(["name", "scale", "offset", "unit", "gain"]), SCALARS,
                    max_size=3),
)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else
                                     "-inf" if v == float("-inf") else repr(v))
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "").replace('"', "") + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"


VALID = {
    "plant": {"fmu": "FMU", "interface": "cs", "linear_model": "analytic"},
    "inputs": {"voltage": "V_coil", "rail_velocity": "zt_dot", "mass": "M"},
    "outputs": {"gap": {"name": "G", "unit": "m"}, "current": "I",
                "velocity": {"name": "Z_dot", "scale": 1.0}},
    "operating_point": {"gap": 0.015, "current": 10.0, "voltage": 100.0},
    "parameters": {"Rc": 10.0},
}
UP_VALID = {  # tests/plant_maps.py's UP_MAP
    "plant": {"fmu": "UPFMU", "interface": "cs", "linear_model": "analytic"},
    "inputs": {"voltage": {"name": "coil_kV", "unit": "kV"},
               "rail_velocity": {"name": "w_rail_up", "scale": -1.0},
               "mass": {"name": "load_t", "unit": "t"}},
    "outputs": {"gap": {"name": "gap_mm", "unit": "mm"},
                "current": {"name": "current_mA", "unit": "mA"},
                "velocity": {"name": "v_up", "scale": -1.0}},
    "parameters": {"R_coil": {"value": 10.0, "paper": "Rc"}},
}


@st.composite
def plant_maps(draw) -> str:
    """A valid map with a few entries changed, dropped or added (so that every check is
    reached), or now and then arbitrary sections, or not TOML at all."""
    kind = draw(st.sampled_from(["roles"] * 6 + ["mutated"] * 3 + ["random", "text"]))
    if kind == "text":
        return draw(st.text(max_size=60))
    if kind == "random":
        tables = {s: {k: draw(VALUES) for k in draw(st.lists(st.sampled_from(KEYS), max_size=4,
                                                             unique=True))}
                  for s in draw(st.lists(st.sampled_from(SECTIONS), max_size=4, unique=True))}
    else:
        tables = {s: {k: dict(v) if isinstance(v, dict) else v for k, v in t.items()}
                  for s, t in draw(st.sampled_from([VALID, UP_VALID])).items()}
        for _ in range(draw(st.integers(1, 3))):
            # a leaf of the valid map (a role table's entries included), or a new key
            leaves = [(t, k) for t in tables.values() for k in t if not isinstance(t[k], dict)]
            leaves += [(v, k) for t in tables.values() for v in t.values()
                       if isinstance(v, dict) for k in v]
            if kind == "roles":  # the roles only: resolution, units and behaviour are fuzzed
                leaves = [(t, k) for s, t in tables.items() if s in ("inputs", "outputs")
                          for k in t]
            table, key = draw(st.sampled_from(leaves))
            if kind == "roles":  # another variable, or the same with another unit or scale
                current = table[key]
                name = current["name"] if isinstance(current, dict) else current
                same = st.fixed_dictionaries({"name": st.just(name)}, optional=ROLE_CHANGES)
                table[key] = draw(st.one_of(ROLE_VALUES, same, same))
                continue
            action = draw(st.sampled_from(["replace"] * (5 if kind == "roles" else 2)
                                          + ["delete", "add"]))
            if action == "delete":
                del table[key]
            elif action == "add":
                table[draw(st.sampled_from(KEYS))] = draw(VALUES)
            else:
                table[key] = draw(st.one_of(PLAUSIBLE, PLAUSIBLE, VALUES))
    return _render(tables)


def _render(tables: dict) -> str:
    lines = []
    for section, table in tables.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="session")
def fmu_paths(fmus, tmp_path_factory) -> tuple[Path, Path]:
    """The project's FMU, and MagLevUpMm.fmu built from tests/cosim/third_party."""
    from pythonfmu.builder import FmuBuilder

    folder = tmp_path_factory.mktemp("fuzz_up")
    FmuBuilder.build_FMU(Path(__file__).parent / "third_party" / "MagLevUpMm.py", dest=folder)
    return Path(fmus.fmi2), folder / "MagLevUpMm.fmu"


def write(folder: Path, text: str, fmu_paths: tuple[Path, Path]) -> Path:
    path = folder / "map.toml"
    own, up = fmu_paths
    path.write_text(text.replace('"FMU"', f'"{own}"').replace('"UPFMU"', f'"{up}"'))
    return path


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(text=plant_maps())
def test_any_map_of_a_real_fmu_resolves_or_its_problems_name_the_map(tmp_path, fmu_paths, text):
    path = write(tmp_path, text, fmu_paths)
    try:
        pm = load_plant_map(path)
    except CosimError as e:  # a map that does not load: named, with its line where it has one
        assert str(e).startswith(("map.toml", f"plant map {path}")), str(e)
        event("refused by the map's own checks")
        return
    kind = pm.interface
    report = inspect_plant(pm.fmu, pm.plant, kind)
    checked = preflight(pm, kind, report)
    event("a role's problem" if any(r.problem for r in report.roles) else
          "a behaviour or model problem" if checked.problems else "passes every check")
    for role in (r for r in report.roles if r.problem):  # every role problem names its line
        assert any(p.startswith("map.toml, line") and role.problem in p
                   for p in checked.problems), (role, checked.problems)
    if checked.problems:
        assert all(isinstance(p, str) and p for p in checked.problems)
        if checked.model is not None:  # the behavioural check's: it names the map
            assert checked.problems[-1].startswith("map.toml"), checked.problems
    else:  # a map that passes: roles resolved, a finite model, the behaviour checked
        assert all(r.value_reference is not None for r in report.roles)
        assert all(np.isfinite(getattr(checked.model, m)).all() for m in ("A", "Bu", "Bd"))
        assert any(n.startswith("behavioural check:") for n in checked.notes)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                HealthCheck.function_scoped_fixture])
@given(text=plant_maps())
def test_check_plant_on_any_map_exits_0_1_or_2_without_a_traceback(tmp_path, fmu_paths, text):
    # a subprocess, where an uncaught exception would print its traceback
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    path = write(tmp_path, text, fmu_paths)
    done = subprocess.run([sys.executable, "-m", "cosim", "check-plant", str(path)],
                          capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode in (0, 1, 2), done.stdout + done.stderr
    assert "Traceback" not in done.stderr, done.stderr


@pytest.mark.parametrize("valid", [VALID, UP_VALID], ids=["own", "up"])
def test_the_unmutated_maps_pass_so_the_mutations_meet_real_checks(tmp_path, fmu_paths, valid):
    path = write(tmp_path, _render(valid), fmu_paths)
    pm = load_plant_map(path)
    checked = preflight(pm, pm.interface)
    assert not checked.problems, checked.problems
