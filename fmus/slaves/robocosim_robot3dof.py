"""FMU ``Robot3Dof``: the 3-DOF robot of the paper's Appendix D (math in :mod:`plant`)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

from pythonfmu import DefaultExperiment

from fmus.slavekit import RobocosimSlave
from plant import RobotParams, RobotPlant


class Robot3Dof(RobocosimSlave):
    """The plant: inputs ``tau``, ``tau_d``; outputs ``q``, ``dq``, ``v``, ``limit_violation``.

    ``q``, ``dq`` and ``limit_violation`` depend on the state only (no feedthrough); ``v``, the
    lumped term of (3), is evaluated at the current state with the current inputs. ``doStep``
    integrates (1) by RK4 with the inputs held over the step (zero-order hold).
    """

    author = "robocosim"
    description = "3-DOF robot arm of Appendix D (Table 1), RK4 with inputs held over a step"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    FEEDTHROUGH: ClassVar[dict[str, tuple[str, ...]]] = {
        "q": (),
        "dq": (),
        "v": ("tau", "tau_d"),
        "limit_violation": (),
    }

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.add_vector_input("tau", "N.m", "Applied joint torque")
        self.add_vector_input("tau_d", "N.m", "External disturbance torque (left side of (1))")
        self.add_vector_output("q", "rad", "Joint position")
        self.add_vector_output("dq", "rad/s", "Joint velocity")
        self.add_vector_output("v", "rad/s2", "Lumped term v of (3) with the nominal inertia")
        self.add_vector_output(
            "limit_violation", "", "q outside [q_min, q_max] (monitored, not enforced)", bool
        )
        self.add_dataclass_parameters(RobotParams)
        for i in range(3):
            self.add_parameter(f"q0[{i + 1}]", 0.0, "rad", f"Initial position (joint {i + 1})")
        for i in range(3):
            self.add_parameter(f"dq0[{i + 1}]", 0.0, "rad/s", f"Initial velocity (joint {i + 1})")
        for i in range(3):
            self.add_parameter(
                f"mbar[{i + 1}]", 1.0, "kg.m2",
                f"Nominal inertia Mbar used for the output v (joint {i + 1})",
            )  # fmt: skip
        self.add_parameter("max_step", 5e-5, "s", "Largest RK4 substep inside a communication step")

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Output vector -> input vectors it depends on (for ModelStructure/Outputs)."""
        return dict(cls.FEEDTHROUGH)

    def _build_model(self) -> RobotPlant:
        return RobotPlant(
            self.dataclass_from_parameters(RobotParams),
            q0=self.vector("q0"),
            dq0=self.vector("dq0"),
            max_step=self._values["max_step"],
        )

    def _compute_output(self, name: str) -> dict[str, Any]:
        plant: RobotPlant = self._model
        if name in ("q", "dq", "limit_violation"):
            # the state's outputs, read together every step: one evaluation for the three
            return {"q": plant.q, "dq": plant.dq,
                    "limit_violation": plant.joint_limit_violation()}
        if name == "v":
            v = self.vector
            return {"v": plant.lumped_term(v("tau"), v("tau_d"), v("mbar"))}
        return {}

    def _step(self, current_time: float, step_size: float) -> None:
        plant: RobotPlant = self._model
        plant.step(step_size, self.vector("tau"), self.vector("tau_d"))
        state = plant.get_state()
        # a sum of finite floats is finite unless it overflows: check each value only then
        if not math.isfinite(sum(state)) and not all(math.isfinite(x) for x in state):
            raise FloatingPointError(
                f"the plant state became non-finite over [{current_time}, "
                f"{current_time + step_size}]"
            )
