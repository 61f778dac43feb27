"""FMU ``PidController``: the PID of Table 2 (math in :mod:`controller.pid`)."""

from __future__ import annotations

from pythonfmu import DefaultExperiment

from controller import PidController as _Pid
from controller import PidParams
from fmus.slavekit import ControllerSlave


class PidController(ControllerSlave):
    """``tau = -(Kp e + Ki int(e) dt + Kd de/dt)``, e = q - qd; the integral advances in doStep."""

    author = "robocosim"
    description = "PID of Table 2: tau = -(Kp e + Ki int e + Kd de), e = q - qd"
    version = "0.1.0"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=1e-3)

    params_cls = PidParams
    controller_cls = _Pid
    DIAGNOSTICS = ()
