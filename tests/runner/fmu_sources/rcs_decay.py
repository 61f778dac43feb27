"""Test FMU: x' = -k x, advanced by the exact exponential over each step."""

import math

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class RcsDecay(Fmi2Slave):
    """x(t_{k+1}) = x(t_k) exp(-k h); also reports the step start time it was given."""

    author = "robocosim tests"
    description = "exponential decay with an exact update"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.k = 2.0
        self.x0 = 1.0
        self.x = 1.0
        self.t_seen = -1.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("x0", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(Real("t_seen", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.x = self.x0

    def do_step(self, current_time, step_size):
        self.x = self.x * math.exp(-self.k * step_size)
        self.t_seen = current_time
        return True
