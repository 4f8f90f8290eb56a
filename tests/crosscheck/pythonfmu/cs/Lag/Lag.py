"""A first-order lag with a gain selector and an on/off switch, built into an FMU by pythonfmu.

Inputs of the three FMI 2 kinds (a Real, an Integer and a Boolean), so that a cross-check of
it shows each reaching the FMU as the input table says; an Integer output counts the steps.
The lag is integrated exactly over each step (x relaxes to gain·u with time constant tau).
"""

import math

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

GAINS = {1: 1.0, 2: 2.0}  # mode → gain; any other mode holds the lag where it is


class Lag(Fmi2Slave):
    author = "maglev-cosim tests"
    description = "first-order lag, gain by mode, on/off"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.mode, self.enabled = 0.0, 1, True
        self.tau = 0.1
        self.y, self.steps = 0.0, 0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        discrete = Fmi2Variability.discrete
        self.register_variable(Integer("mode", causality=Fmi2Causality.input,
                                       variability=discrete))
        self.register_variable(Boolean("enabled", causality=Fmi2Causality.input,
                                       variability=discrete))
        self.register_variable(Real("tau", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        self.register_variable(Integer("steps", causality=Fmi2Causality.output,
                                       variability=discrete))

    def do_step(self, current_time, step_size):
        if self.enabled and self.mode in GAINS:
            target = GAINS[self.mode] * self.u
            self.y = target + (self.y - target) * math.exp(-step_size / self.tau)
        self.steps += 1
        return True
