"""Sweep configs: expansion and sampling are exact and stable; a bad config is one clear error."""

import pytest

from cosim.errors import ConfigError
from cosim.sweep import expand, parse_config


def test_grid_times_samples_gives_every_combination_once(small_config):
    from cosim.sweep import load_config

    config = load_config(small_config)
    cases = expand(config)
    # 2 masses × 2 controllers × 2 samples of Rc
    assert config.size == len(cases) == 8
    assert len({c.run_id for c in cases}) == 8
    rc = sorted({c.factors["plant.Rc"] for c in cases})
    assert len(rc) == 2 and all(8.0 <= v <= 12.0 for v in rc)  # uniform on [8, 12]
    lqr_heavy = [c.spec for c in cases if c.factors["controller.name"] == "lqr"
                 and c.factors["scenario.mass_kg"] == 1600.0]
    assert [s["controller"] for s in lqr_heavy] == ["lqr", "lqr"]
    assert lqr_heavy[0]["scenario_options"] == {"mass_kg": 1600.0}
    assert lqr_heavy[0]["plant_parameters"]["Rc"] in rc


def test_ids_and_samples_are_stable_and_depend_on_the_base(small_config):
    text = small_config.read_text()
    first, again = expand(parse_config(text)), expand(parse_config(text))
    # Same text, same seed: the same values bit for bit and the same ids.
    assert [c.factors for c in first] == [c.factors for c in again]
    assert [c.run_id for c in first] == [c.run_id for c in again]
    longer = expand(parse_config(text.replace("stop_s = 0.3", "stop_s = 0.4")))
    assert not {c.run_id for c in longer} & {c.run_id for c in first}
    reseeded = expand(parse_config(text.replace("seed = 7", "seed = 8")))
    assert reseeded[0].factors["plant.Rc"] != first[0].factors["plant.Rc"]


def test_normal_samples_have_the_asked_mean_and_spread():
    config = parse_config({"factors": {"plant.Lc": {"distribution": "normal", "mean": 0.1,
                                                    "std": 0.01}},
                           "sampling": {"count": 2000, "seed": 1}})
    values = [c.factors["plant.Lc"] for c in expand(config)]
    mean = sum(values) / len(values)
    std = (sum((v - mean) ** 2 for v in values) / len(values)) ** 0.5
    # Standard error of the mean is 0.01/√2000 ≈ 2.2e-4; 5 of them is far from chance.
    assert mean == pytest.approx(0.1, abs=1.2e-3)
    assert std == pytest.approx(0.01, rel=0.08)  # sampling error of a std at n = 2000: ~1.6 %


def test_nested_tables_address_factors_like_quoted_keys():
    quoted = parse_config('[factors]\n"plant.Rc" = [8.0, 12.0]\n')
    nested = parse_config("[factors.plant]\nRc = [8.0, 12.0]\n")
    assert [c.spec for c in expand(quoted)] == [c.spec for c in expand(nested)]


@pytest.mark.parametrize(
    "text,expected",
    [
        ("[run\nstop_s = 1", "not valid TOML"),
        ("[runs]\nstop_s = 1", "line 1: runs: unknown section"),
        ("[run]\nstop = 1.0", "line 2: run.stop: unknown key; [run] takes"),
        ("[factors]\n\"plant.Kf\" = [1.0]", "line 2: factors.plant.Kf: unknown plant parameter"),
        ("[factors]\n\"wheel.size\" = [1.0]", "section plant, scenario, controller or run"),
        ("[factors]\n\"plant.Rc\" = {distribution = \"beta\", a = 1}", "unknown distribution"),
        ("[factors]\n\"plant.Rc\" = {distribution = \"uniform\", low = 8}", "low and high"),
        ("[factors]\n\"plant.Rc\" = {distribution = \"uniform\", low = 9, high = 8}",
         "low < high"),
        ("[factors]\n\"plant.Rc\" = {distribution = \"normal\", mean = 10, std = 1}",
         "give [sampling] count"),
        ("[factors]\n\"scenario.seed\" = {distribution = \"uniform\", low = 0, high = 9}\n"
         "[sampling]\ncount = 3", "cannot be sampled"),
        ("[factors]\n\"controller.name\" = [\"no-such-controller\"]",
         "unknown value 'no-such-controller'"),
        ("[factors]\n\"scenario.speed\" = [10.0]", "has no option(s) speed"),
        ("[factors]\n\"scenario.mass_kg\" = [1000.0, 1000.0]", "lists a value twice"),
        ("[factors]\n\"scenario.mass_kg\" = [\"heavy\"]", "must be a float"),
        ("[run]\nstop_s = 1.0005", "not a whole number"),
        ("[run]\nplant = \"missing.fmu\"", "does not exist"),
        ("[sampling]\ncount = 3", "no factor has a distribution"),
        ("[factors]\n\"plant.Rc\" = [8.0]\n[figures]\nmap = [\"plant.Rc\", \"plant.Lc\"]",
         "must name two factors"),
        # every value by its option's rule (cosim.options), as on the command line
        ("[factors]\n\"plant.Rc\" = {distribution = \"uniform\", low = -inf, high = 12}\n"
         "[sampling]\ncount = 2", "line 2: factors.plant.Rc: low must be a finite number"),
        ("[factors]\n\"plant.Rc\" = {distribution = \"normal\", mean = 10, std = inf}\n"
         "[sampling]\ncount = 2", "factors.plant.Rc: std must be a finite number, got inf"),
        ("[factors]\n\"controller.observer_gain\" = {distribution = \"uniform\", low = -5, "
         "high = 20}\n[sampling]\ncount = 2",
         "low must be positive, got -5.0: every sample must be a valid controller.observer_gain"),
        ("[factors]\n\"plant.Rc\" = [8.0, nan]", "line 2: plant.Rc: must be a finite number"),
        ("[factors]\n\"controller.observer_gain\" = [15, 0]", "must be positive, got 0.0"),
        ("[factors]\n\"run.rtol\" = [1e-6, 1.5]", "run.rtol: must be below 1, got 1.5"),
        ("[plant]\nRc = nan", "line 2: plant.Rc: must be a finite number, got nan"),
        ("[controller]\nname = \"lqri\"\nintegral_weight = 0",
         "line 3: controller.integral_weight: must be positive, got 0.0"),
        ("[scenario]\nmass_kg = inf", "line 2: scenario.mass_kg: must be a finite number"),
        ("[factors]\n\"scenario.seed\" = [1, -2]", "scenario.seed: must be at least 0, got -2"),
    ],
)
def test_bad_config_is_one_config_error_naming_the_key(text, expected):
    with pytest.raises(ConfigError) as e:
        parse_config(text, source="s.toml")
    assert expected in str(e.value)
    assert len(str(e.value).splitlines()) == 1


def test_every_listed_scenario_value_is_checked_up_front():
    text = '[factors]\n"scenario.mass_kg" = [1000.0, -5.0]\n'
    with pytest.raises(ConfigError, match="line 2: scenario.mass_kg: must be positive"):
        parse_config(text, source="s.toml")
    # a value that is wrong only with the others: the scenario itself is built for each
    text = '[scenario]\nname = "load"\n[factors]\n"scenario.ramp_end_s" = [3.0, 0.5]\n'
    with pytest.raises(ConfigError, match="the load ramp must end after it starts"):
        parse_config(text, source="s.toml")


def test_a_bad_stop_time_is_told_in_the_configs_own_words():
    with pytest.raises(ConfigError, match=r"use run.stop_s = 1"):
        parse_config("[run]\nstop_s = 1.0005", source="s.toml")


def test_a_sampled_scenario_factor_is_checked_at_the_ends_of_its_range():
    base = '[scenario]\nname = "load"\n[sampling]\ncount = 2\n[factors]\n'
    # the ramp starts at 1 s: ends drawn from [2, 4] s are fine, from [0.2, 0.5] s never
    config = parse_config(base + '"scenario.ramp_end_s" = {distribution = "uniform", '
                          "low = 2.0, high = 4.0}\n", source="s.toml")
    assert all(2.0 <= c.spec["scenario_options"]["ramp_end_s"] < 4.0 for c in expand(config))
    with pytest.raises(ConfigError, match="the load ramp must end after it starts"):
        parse_config(base + '"scenario.ramp_end_s" = {distribution = "uniform", '
                     "low = 0.2, high = 0.5}\n", source="s.toml")
