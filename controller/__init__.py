"""The paper's control laws as plain math (no FMI): PID, LND (Appendix C), NDLC (eqs 5-22)."""

from controller.lnd import LndController
from controller.ndlc import NdlcController
from controller.params import LndParams, NdlcParams, PidParams
from controller.pid import PidController
from controller.signals import SineVector, paper_disturbance, paper_reference

__all__ = [
    "LndController",
    "LndParams",
    "NdlcController",
    "NdlcParams",
    "PidController",
    "PidParams",
    "SineVector",
    "paper_disturbance",
    "paper_reference",
]
