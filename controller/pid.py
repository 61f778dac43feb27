"""PID controller of Table 2: ``tau = -(Kp e + Ki int(e) dt + Kd de/dt)`` with ``e = q - q_d``."""

from __future__ import annotations

from controller.base import SampledController, Vec3
from controller.params import PidParams


class PidController(SampledController):
    """PID on the joint errors; the integral is stepped by explicit Euler at the sample rate.

    Parameters
    ----------
    params
        Gains (Table 2 by default).
    """

    def __init__(self, params: PidParams | None = None) -> None:
        self.params = params if params is not None else PidParams()
        self.reset()

    def reset(self) -> None:
        """Zero the integral of the error."""
        self._integral = (0.0, 0.0, 0.0)
        self._cache: tuple | None = None
        self._computed = False

    def _state_attrs(self) -> tuple[str, ...]:
        return ("_integral",)

    def compute(self, q: Vec3, dq: Vec3, qd: Vec3, dqd: Vec3, ddqd: Vec3) -> Vec3:
        """Torque ``-(Kp e + Ki I + Kd de)`` at t_k (N·m); I is the integral up to t_k."""
        kp, ki, kd = self.params.kp, self.params.ki, self.params.kd
        integ = self._integral
        e = (q[0] - qd[0], q[1] - qd[1], q[2] - qd[2])
        tau = (
            -(kp[0] * e[0] + ki[0] * integ[0] + kd[0] * (dq[0] - dqd[0])),
            -(kp[1] * e[1] + ki[1] * integ[1] + kd[1] * (dq[1] - dqd[1])),
            -(kp[2] * e[2] + ki[2] * integ[2] + kd[2] * (dq[2] - dqd[2])),
        )
        self._cache = e
        self._computed = True
        return tau

    def _advance(self, h: float) -> None:
        e = self._cache
        i = self._integral
        self._integral = (i[0] + h * e[0], i[1] + h * e[1], i[2] + h * e[2])

    def diagnostics(self) -> dict[str, Vec3]:
        """``integral``: the integral of the error used by the last compute (rad·s)."""
        return {"integral": self._integral}
