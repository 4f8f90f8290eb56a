"""Controllers: the paper's composite DOBC and its baselines, designed from a linear model.

The registry of controllers (`CONTROLLER_KINDS`: name, design, options, observer) lives in
controllers.design, beside the design functions.
"""

from __future__ import annotations

from controllers.design import (
    CONTROLLER_KINDS,
    CONTROLLERS,
    ControllerKind,
    compensation_gain,
    design_controller,
    design_defaults,
    design_dobc,
    design_lqr,
    design_lqri,
    design_options,
    lqr_gain,
    observer_zoh,
)
from controllers.discrete import DiscreteController
from controllers.linear_model import LinearModel, paper_model

__all__ = [
    "CONTROLLERS", "CONTROLLER_KINDS", "ControllerKind", "DiscreteController", "LinearModel",
    "compensation_gain", "design_controller", "design_defaults", "design_dobc", "design_lqr",
    "design_lqri", "design_options", "lqr_gain", "observer_zoh", "paper_model",
]
