"""Common shape of the sampled controllers: measure at t_k, hold the torque over [t_k, t_k+h].

Each controller splits one sample into two calls so that an FMU can expose the torque as a
direct feedthrough of its inputs and advance its state in ``doStep``:

- :meth:`compute` evaluates the control law at t_k from the measurements and the current
  state, without changing the state;
- :meth:`advance` steps the adaptive states over [t_k, t_k + h] with the derivatives of the
  continuous-time laws evaluated at t_k (explicit Euler, unless a controller says otherwise),
  using the inputs of the last :meth:`compute`.
"""

from __future__ import annotations

import copy
from typing import Any

Vec3 = tuple[float, float, float]


class SampledController:
    """Base class: state handling and the ``sample`` convenience; subclasses do the math."""

    _computed: bool = False

    def compute(self, q: Vec3, dq: Vec3, qd: Vec3, dqd: Vec3, ddqd: Vec3) -> Vec3:
        """Control torque (N·m) at t_k from the measurements and the reference."""
        raise NotImplementedError

    def _advance(self, h: float) -> None:
        raise NotImplementedError

    def advance(self, h: float) -> None:
        """Advance the internal state by ``h`` seconds using the last :meth:`compute` inputs."""
        if not self._computed:
            raise RuntimeError(
                f"{type(self).__name__}.advance() needs a compute() at the start of the step"
            )
        if not h > 0:
            raise ValueError(f"step h={h!r} must be positive")
        self._advance(h)
        self._computed = False

    def sample(self, h: float, q: Vec3, dq: Vec3, qd: Vec3, dqd: Vec3, ddqd: Vec3) -> Vec3:
        """One controller sample: the torque held over [t_k, t_k+h], then advance the state."""
        tau = self.compute(q, dq, qd, dqd, ddqd)
        self.advance(h)
        return tau

    def diagnostics(self) -> dict[str, Vec3]:
        """Diagnostic signals of the last :meth:`compute` (name -> 3 floats)."""
        return {}

    def _state_attrs(self) -> tuple[str, ...]:
        raise NotImplementedError

    def get_state(self) -> dict[str, Any]:
        """A deep copy of the whole internal state, including the last compute's cache."""
        names = (*self._state_attrs(), "_computed", "_cache")
        return {n: copy.deepcopy(getattr(self, n, None)) for n in names}

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore a state returned by :meth:`get_state` (the state is copied, not shared)."""
        for name, value in state.items():
            setattr(self, name, copy.deepcopy(value))
