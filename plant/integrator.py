"""Fixed-step RK4 integration of the robot over one communication step.

The applied torques are held constant over the communication step (zero-order hold, the way a
sampled controller drives the plant); the step is split into ``ceil(h / max_step)`` equal RK4
substeps so that the plant's accuracy does not depend on the communication step.
"""

from __future__ import annotations

import math

from plant.dynamics import make_lumped_term, make_state_derivative
from plant.params import RobotParams, Vec3

# A relative slack so that h = 1e-3 with max_step = 1e-4 gives 10 substeps, not 11, despite
# floating-point rounding of h / max_step.
_SUBSTEP_SLACK = 1e-9


def substep_count(h: float, max_step: float) -> int:
    """Number of equal RK4 substeps that keeps each one at or below ``max_step``."""
    if not (h > 0 and math.isfinite(h)):
        raise ValueError(f"communication step h={h!r} must be a positive finite number")
    if not (max_step > 0 and math.isfinite(max_step)):
        raise ValueError(f"max_step={max_step!r} must be a positive finite number")
    return max(1, math.ceil(h / max_step * (1.0 - _SUBSTEP_SLACK)))


class RobotPlant:
    """The 3-DOF robot of Appendix D with its state, stepped by RK4 at a fixed substep.

    Parameters
    ----------
    params
        Physical parameters and model readings.
    q0, dq0
        Initial joint positions (rad) and velocities (rad/s).
    max_step
        Largest RK4 substep (s) inside one communication step.
    """

    def __init__(
        self,
        params: RobotParams | None = None,
        q0: Vec3 = (0.0, 0.0, 0.0),
        dq0: Vec3 = (0.0, 0.0, 0.0),
        max_step: float = 5e-5,
    ) -> None:
        self.params = params if params is not None else RobotParams()
        substep_count(1.0, max_step)  # validates max_step
        self.max_step = float(max_step)
        self._deriv = make_state_derivative(self.params)
        self._lumped = make_lumped_term(self.params)
        self._x = (*map(float, q0), *map(float, dq0))
        if len(self._x) != 6 or not all(math.isfinite(v) for v in self._x):
            raise ValueError(f"initial state q0={q0!r}, dq0={dq0!r}: expected 3+3 finite numbers")

    @property
    def q(self) -> Vec3:
        """Joint positions (rad)."""
        return self._x[0:3]

    @property
    def dq(self) -> Vec3:
        """Joint velocities (rad/s)."""
        return self._x[3:6]

    def get_state(self) -> tuple[float, ...]:
        """The full integrator state (q1..q3, dq1..dq3); immutable, so safe to keep."""
        return self._x

    def set_state(self, state: tuple[float, ...]) -> None:
        """Restore a state returned by :meth:`get_state`."""
        if len(state) != 6:
            raise ValueError(f"plant state must have 6 entries, got {len(state)}")
        self._x = tuple(float(v) for v in state)

    def step(self, h: float, tau: Vec3, tau_d: Vec3 = (0.0, 0.0, 0.0)) -> None:
        """Advance the state by ``h`` seconds with ``tau`` and ``tau_d`` held constant (N·m)."""
        n = substep_count(h, self.max_step)
        dt = h / n
        half = 0.5 * dt
        sixth = dt / 6.0
        r1 = tau[0] - tau_d[0]
        r2 = tau[1] - tau_d[1]
        r3 = tau[2] - tau_d[2]
        f = self._deriv
        x0, x1, x2, x3, x4, x5 = self._x
        for _ in range(n):
            k1 = f(x0, x1, x2, x3, x4, x5, r1, r2, r3)
            k2 = f(
                x0 + half * k1[0], x1 + half * k1[1], x2 + half * k1[2],
                x3 + half * k1[3], x4 + half * k1[4], x5 + half * k1[5], r1, r2, r3,
            )  # fmt: skip
            k3 = f(
                x0 + half * k2[0], x1 + half * k2[1], x2 + half * k2[2],
                x3 + half * k2[3], x4 + half * k2[4], x5 + half * k2[5], r1, r2, r3,
            )  # fmt: skip
            k4 = f(
                x0 + dt * k3[0], x1 + dt * k3[1], x2 + dt * k3[2],
                x3 + dt * k3[3], x4 + dt * k3[4], x5 + dt * k3[5], r1, r2, r3,
            )  # fmt: skip
            x0 += sixth * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            x1 += sixth * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            x2 += sixth * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            x3 += sixth * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            x4 += sixth * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            x5 += sixth * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
        self._x = (x0, x1, x2, x3, x4, x5)

    def acceleration(self, tau: Vec3, tau_d: Vec3 = (0.0, 0.0, 0.0)) -> Vec3:
        """Joint accelerations (rad/s²) at the current state under ``tau`` and ``tau_d``."""
        d = self._deriv(*self._x, tau[0] - tau_d[0], tau[1] - tau_d[1], tau[2] - tau_d[2])
        return d[3:6]

    def lumped_term(
        self, tau: Vec3, tau_d: Vec3 = (0.0, 0.0, 0.0), mbar: Vec3 = (1.0, 1.0, 1.0)
    ) -> Vec3:
        """Lumped term v of (3) at the current state (rad/s²).

        Same value as :func:`plant.dynamics.lumped_term` of :attr:`q`, :attr:`dq`.
        """
        x = self._x
        return self._lumped(x[0:3], x[3:6], tau, tau_d, mbar)

    def joint_limit_violation(self) -> tuple[bool, bool, bool]:
        """Per joint, whether q lies outside ``[q_min, q_max]`` (limits are only monitored)."""
        q = self._x
        lo, hi = self.params.q_min, self.params.q_max
        return (
            not lo[0] <= q[0] <= hi[0],
            not lo[1] <= q[1] <= hi[1],
            not lo[2] <= q[2] <= hi[2],
        )
