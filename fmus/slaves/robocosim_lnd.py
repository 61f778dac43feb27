"""FMU ``LndController``: the LND backstepping controller of Appendix C (:mod:`controller.lnd`)."""

from __future__ import annotations

from pythonfmu import DefaultExperiment

from controller import LndController as _Lnd
from controller import LndParams
from fmus.slavekit import ControllerSlave


class LndController(ControllerSlave):
    """LND of Appendix C with Table 2's gains; observer and network weights advance in doStep."""

    author = "robocosim"
    description = "LND backstepping controller of Appendix C with Table 2's gains"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-4)

    params_cls = LndParams
    controller_cls = _Lnd
    DIAGNOSTICS = (
        ("phi_hat", "rad/s2", "Disturbance-observer estimate phi_hat of (C.4)"),
        ("nn_out", "rad/s2", "RBF network output of (C.3)"),
        ("z", "rad/s", "Velocity error z = dq - r of (C.1)"),
    )
