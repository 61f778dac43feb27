"""The 3-DOF robot of the paper's Appendix D as plain math (no FMI): dynamics and integrator."""

from plant.dynamics import (
    acceleration,
    coriolis_matrix,
    coriolis_vector,
    friction_vector,
    gravity_vector,
    lumped_term,
    mass_matrix,
)
from plant.integrator import RobotPlant, substep_count
from plant.params import RobotParams

__all__ = [
    "RobotParams",
    "RobotPlant",
    "acceleration",
    "coriolis_matrix",
    "coriolis_vector",
    "friction_vector",
    "gravity_vector",
    "lumped_term",
    "mass_matrix",
    "substep_count",
]
