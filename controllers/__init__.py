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
                      u_limit_V: float | None = None, observer_gain: float = 15.0,
                      integral_weight: float | None = None) -> DiscreteController:
    """The named controller for this linear model, discretised at the communication step.

    observer_gain: L = observer_gain·I for the DOBC (eq. 28: 15).
    integral_weight: LQR-I weight on ∫gap; None matches the DOBC loop's slowest pole.
    """
    if name == "dobc":
        return design_dobc(model, step_s, observer_gain=observer_gain, u_limit_V=u_limit_V)
    if name == "lqr":
        return design_lqr(model, step_s, u_limit_V=u_limit_V)
    if name == "lqri":
        return design_lqri(model, step_s, integral_weight=integral_weight, u_limit_V=u_limit_V,
                           observer_gain=observer_gain)
    raise ValueError(f"unknown controller {name!r}: choose one of {', '.join(CONTROLLERS)}")


__all__ = [
    "CONTROLLERS", "DiscreteController", "LinearModel", "compensation_gain", "design_controller",
    "design_dobc", "design_lqr", "design_lqri", "lqr_gain", "observer_zoh", "paper_model",
]
