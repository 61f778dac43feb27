"""Test FMU: a source whose output is the number of steps taken plus one."""

from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class RcsRamp(Fmi2Slave):
    """y = (steps done) + 1, so y(t_k) = k + 1 exactly."""

    author = "robocosim tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.y = 1.0
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        self.y += 1.0
        return True
