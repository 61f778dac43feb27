"""FMU ``NdlcController``: the paper's neural-disturbance learning controller, eqs (5)-(22)."""

from __future__ import annotations

from pythonfmu import DefaultExperiment

from controller import NdlcController as _Ndlc
from controller import NdlcParams
from fmus.slavekit import ControllerSlave


class NdlcController(ControllerSlave):
    """NDLC with Table 2's gains; network weights and the disturbance model advance in doStep."""

    author = "robocosim"
    description = "Neural-disturbance learning controller (NDLC) of eqs (5)-(22), Table 2 gains"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-4)

    params_cls = NdlcParams
    controller_cls = _Ndlc
    DIAGNOSTICS = (
        ("s", "rad/s", "Sliding variable s of (9)"),
        ("v_hat", "rad/s2", "Learned lumped term v_hat of (5)"),
        ("delta_hat", "rad/s2", "Disturbance estimate delta_hat of (21)"),
        ("sigma", "rad", "Constraint-transformed error sigma of (8)"),
        ("tau_c", "N.m", "Network input tau_c (previous sample)"),
    )
