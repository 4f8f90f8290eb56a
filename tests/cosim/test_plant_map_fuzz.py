"""Fuzzing plant maps: whatever a user writes, the answer is a map or one PlantError line."""

import contextlib
import io

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.cli import main
from cosim.errors import CosimError
from cosim.plant.map import load_plant_map

SECTIONS = ["plant", "inputs", "outputs", "operating_point", "parameters", "linear_model",
            "output", "extra"]
KEYS = ["fmu", "interface", "linear_model", "isolate", "timeout_s", "voltage", "rail_velocity",
        "mass", "gap", "current", "velocity", "Rc", "A", "Bu", "Bd", "C", "name", "scale",
        "unit", "offset", "typo"]
SCALARS = st.one_of(
    st.text(alphabet="abcdefGIV_z0.m/s ", max_size=8), st.integers(-3, 3),
    st.floats(allow_nan=True, allow_infinity=True), st.booleans(),
    st.sampled_from(["cs", "me", "fmu", "auto", "mm", "V", "N", "G", "I", "Z_dot", "V_coil"]),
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
    "plant": {"fmu": "plant.fmu", "interface": "cs", "linear_model": "analytic"},
    "inputs": {"voltage": "V_coil", "rail_velocity": "zt_dot", "mass": "M"},
    "outputs": {"gap": {"name": "G", "unit": "m"}, "current": "I",
                "velocity": {"name": "Z_dot", "scale": 1.0}},
    "operating_point": {"gap": 0.015, "current": 10.0, "voltage": 100.0},
    "parameters": {"Rc": 10.0},
}


@st.composite
def plant_maps(draw) -> str:
    """A valid map with a few entries changed, dropped or added (so that every check is
    reached), or now and then arbitrary sections, or not TOML at all."""
    kind = draw(st.sampled_from(["mutated", "mutated", "mutated", "random", "text"]))
    if kind == "text":
        return draw(st.text(max_size=60))
    if kind == "random":
        tables = {s: {k: draw(VALUES) for k in draw(st.lists(st.sampled_from(KEYS), max_size=4,
                                                             unique=True))}
                  for s in draw(st.lists(st.sampled_from(SECTIONS), max_size=4, unique=True))}
    else:
        tables = {s: {k: dict(v) if isinstance(v, dict) else v for k, v in t.items()}
                  for s, t in VALID.items()}
        for _ in range(draw(st.integers(1, 3))):
            # a leaf of the valid map (a role table's entries included), or a new key
            leaves = [(t, k) for t in tables.values() for k in t if not isinstance(t[k], dict)]
            leaves += [(v, k) for t in tables.values() for v in t.values()
                       if isinstance(v, dict) for k in v]
            table, key = draw(st.sampled_from(leaves))
            action = draw(st.sampled_from(["replace", "replace", "delete", "add"]))
            if action == "delete":
                del table[key]
            elif action == "add":
                table[draw(st.sampled_from(KEYS))] = draw(VALUES)
            else:
                table[key] = draw(VALUES)
    lines = []
    for section, table in tables.items():
        lines.append(f"[{section}]")
        lines += [f"{key} = {_toml_value(value)}" for key, value in table.items()]
    return "\n".join(lines) + "\n"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(text=plant_maps())
def test_any_map_loads_or_is_one_plant_error(tmp_path, text):
    path = tmp_path / "map.toml"
    path.write_text(text)
    try:
        load_plant_map(path)
    except CosimError as e:
        assert str(e) and "Traceback" not in str(e)  # a message, no other exception type


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(text=plant_maps())
def test_check_plant_on_any_map_exits_0_1_or_2_without_a_traceback(tmp_path, text):
    path = tmp_path / "map.toml"
    path.write_text(text)
    stderr = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(stderr):
        code = main(["check-plant", str(path)])
    assert code in (0, 1, 2)
    assert "Traceback" not in stderr.getvalue()
