"""Test FMU: y = g * u, a direct feedthrough (y is computed when read)."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class RcsGain(Fmi2Slave):
    """Static gain with direct feedthrough."""

    author = "robocosim tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.g = 2.0
        self.u = 0.0
        self.register_variable(Real("g", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.g * self.u))

    def do_step(self, current_time, step_size):
        return True
