"""Test FMU that misbehaves on request: NaN output, refused step, exception; limit flag."""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status


class RcsFaulty(Fmi2Slave):
    """mode 0: fine, 1: y = NaN, 2: do_step returns False, 3: do_step raises; from fail_time."""

    author = "robocosim tests"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode = 0
        self.fail_time = 1.0
        self.limit_on = 1e9
        self.limit_off = 1e9
        self.y = 0.0
        self.q = [0.0, 0.0, 0.0]
        self.limit = False
        self.register_variable(Integer("mode", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed))
        for name in ("fail_time", "limit_on", "limit_off"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self.register_variable(Real("y", causality=Fmi2Causality.output))
        for i in range(3):
            self.register_variable(Real(f"q[{i + 1}]", causality=Fmi2Causality.output,
                                        getter=lambda i=i: self.q[i]))
        self.register_variable(Boolean("limit_violation[1]", causality=Fmi2Causality.output,
                                       variability=Fmi2Variability.discrete,
                                       getter=lambda: self.limit))

    def do_step(self, current_time, step_size):
        t = current_time + step_size
        self.y = t
        self.q = [t, 2 * t, 3 * t]
        self.limit = self.limit_on <= t < self.limit_off
        if self.mode and t >= self.fail_time - 1e-12:
            self.log(f"failing on purpose at t={t}", Fmi2Status.error)
            if self.mode == 1:
                self.y = float("nan")
            elif self.mode == 2:
                return False
            elif self.mode == 3:
                raise RuntimeError("deliberate failure")
        return True
