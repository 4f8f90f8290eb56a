"""From a sweep configuration to its runs: grid × seeded samples, each a complete run spec.

A run is identified by a hash of its factor values and of the base it modifies, so a resumed
sweep recognises what it has already run, whatever order the runs finished in.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass

import numpy as np

from cosim.sweep.config import SweepConfig


@dataclass(frozen=True)
class Case:
    """One run of a sweep: its index, id, factor values and the options `run_on` takes."""

    index: int
    run_id: str
    factors: dict
    spec: dict


def samples(config: SweepConfig) -> list[dict[str, float]]:
    """`count` joint samples of the distribution factors, from one seeded generator."""
    if not config.sampled:
        return [{}]
    rng = np.random.default_rng(config.seed)
    columns = {}
    for f in config.sampled:  # one draw of `count` per factor, in config order
        if f.distribution == "uniform":
            drawn = rng.uniform(f.parameters["low"], f.parameters["high"], size=config.count)
        else:
            drawn = rng.normal(f.parameters["mean"], f.parameters["std"], size=config.count)
        columns[f.address] = [float(x) for x in drawn]
    return [{a: columns[a][i] for a in columns} for i in range(config.count)]


def expand(config: SweepConfig) -> list[Case]:
    """Every run of the sweep, in a fixed order: the grid (last factor fastest) × samples."""
    grid = config.grid
    base = base_spec(config)
    fingerprint = json.dumps(base, sort_keys=True)
    drawn = samples(config)
    cases = []
    points = itertools.product(*(f.values for f in grid))
    for index, (point, sample) in enumerate(itertools.product(points, drawn)):
        values = {f.address: v for f, v in zip(grid, point, strict=True)} | sample
        ordered = {f.address: values[f.address] for f in config.factors}
        digest = hashlib.sha256(
            json.dumps([fingerprint, ordered], sort_keys=True).encode()).hexdigest()
        cases.append(Case(index=index, run_id=digest[:16], factors=ordered,
                          spec=apply(base, ordered)))
    return cases


def base_spec(config: SweepConfig) -> dict:
    """The options of the base run, as the worker passes them to open_plant and run_on."""
    c, r = config.controller, config.run
    return {
        "interface": r["interface"], "rtol": r["rtol"], "plant_map": r["plant_map"],
        "controller": c["name"], "observer_gain": c["observer_gain"],
        "integral_weight": c["integral_weight"], "voltage_limit": c["voltage_limit"],
        "redesign": c["redesign"],
        "scenario": config.scenario["name"],
        "scenario_options": {k: v for k, v in config.scenario.items() if k != "name"},
        "step_s": r["step_s"], "stop_s": r["stop_s"], "start_s": r["start_s"],
        "plant_parameters": dict(config.plant),
    }


def apply(base: dict, factors: dict) -> dict:
    """The base spec with the factor values put where they belong."""
    spec = base | {"scenario_options": dict(base["scenario_options"]),
                   "plant_parameters": dict(base["plant_parameters"])}
    for address, value in factors.items():
        section, key = address.split(".", 1)
        if section == "plant":
            spec["plant_parameters"][key] = value
        elif section == "scenario":
            if key == "name":
                spec["scenario"] = value
            else:
                spec["scenario_options"][key] = value
        elif section == "controller":
            spec["controller" if key == "name" else key] = value
        else:
            spec[key] = value
    return spec
