"""Fuzzing suite files: whatever a user writes, the answer is a suite or one ConfigError line
that names the file (and, for a key it can find, its line)."""

import re

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.errors import ConfigError
from cosim.regress.suite import load_suite

KEYS = ["kind", "controller", "scenario", "interface", "fmi_version", "step_s", "stop_s",
        "start_s", "rtol", "record_interval_s", "tolerances", "observer_gain",
        "integral_weight", "voltage_limit", "scenario_options", "plant_parameters", "inputs",
        "input_rule", "outputs", "start_values", "fmu", "plant_map", "typo"]
SCALARS = st.one_of(
    st.sampled_from(['"closed-loop"', '"fmu"', '"dobc"', '"lqr"', '"track"', '"load"', '"cs"',
                     '"me"', '"hold"', '"linear"', '"closed-loop "', '"x.fmu"', "true", "2",
                     "3", "0", "-1", "1e-3", "0.0015", "5.0", "nan", "inf", '"maglev-plant"']),
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.integers(-5, 5).map(str))
VALUES = st.one_of(SCALARS, st.lists(SCALARS, max_size=3).map(lambda v: f"[{', '.join(v)}]"),
                   st.dictionaries(st.sampled_from(["gap", "atol", "rtol", "speed_m_s", "G"]),
                                   SCALARS, max_size=2).map(
                       lambda d: "{ " + ", ".join(f"{k} = {v}" for k, v in d.items()) + " }"))
BASE = {"kind": '"closed-loop"', "controller": '"dobc"', "scenario": '"track"'}


@st.composite
def suites(draw) -> str:
    if draw(st.integers(0, 9)) == 0:  # not TOML at all, now and then
        return draw(st.text(max_size=60))
    lines = []
    for name in draw(st.lists(st.sampled_from(["a", "b-1", '"x y"', "c.d"]), min_size=1,
                              max_size=2, unique=True)):
        case = dict(BASE)
        for key in draw(st.lists(st.sampled_from(KEYS), max_size=4, unique=True)):
            if draw(st.booleans()) and key in case:
                del case[key]
            else:
                case[key] = draw(VALUES)
        lines += [f"[case.{name}]", *(f"{k} = {v}" for k, v in case.items())]
    return "\n".join(lines) + "\n"


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=suites())
def test_any_text_is_a_suite_or_one_error_naming_the_file(tmp_path, text):
    path = tmp_path / "suite.toml"
    path.write_text(text, encoding="utf-8")
    try:
        suite = load_suite(path)
    except ConfigError as e:
        message = str(e)
        assert len(message.splitlines()) == 1, message
        assert message.startswith(str(path)), message
        line = re.match(rf"{re.escape(str(path))}, line (\d+): ", message)
        if line:
            assert 1 <= int(line.group(1)) <= len(text.splitlines()), message
        return
    assert suite.cases  # a suite has at least one case, each checked
