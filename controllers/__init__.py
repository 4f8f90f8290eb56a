"""Controllers: the paper's composite DOBC and its baselines, designed from a linear model."""

from __future__ import annotations

from controllers.design import (
    compensation_gain,
    design_dobc,
    design_lqr,
    design_lqri,
    lqr_gain,
    observer_zoh,
)
from controllers.discrete import DiscreteController
from controllers.linear_model import LinearModel, paper_model

CONTROLLERS = ("dobc", "lqr", "lqri")


def design_controller(name: str, model: LinearModel, step_s: float,
                      u_limit_V: float | None = None) -> DiscreteController:
    """The named controller for this linear model, discretised at the communication step."""
    if name == "dobc":
        return design_dobc(model, step_s, u_limit_V=u_limit_V)
    if name == "lqr":
        return design_lqr(model, step_s, u_limit_V=u_limit_V)
    if name == "lqri":
        return design_lqri(model, step_s, u_limit_V=u_limit_V)
    raise ValueError(f"unknown controller {name!r}: choose one of {', '.join(CONTROLLERS)}")


__all__ = [
    "CONTROLLERS", "DiscreteController", "LinearModel", "compensation_gain", "design_controller",
    "design_dobc", "design_lqr", "design_lqri", "lqr_gain", "observer_zoh", "paper_model",
]
