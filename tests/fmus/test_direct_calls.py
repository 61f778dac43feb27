"""The FMU loader's direct calls into the slave (fmus/native/pythonfmu_shim.c).

fmi2GetReal, fmi2GetBoolean, fmi2SetReal and fmi2DoStep skip pythonfmu's C++ layer and call
the slave object themselves; ``ROBOCOSIM_FMU_FAST_PATH=0`` sends every call through pythonfmu.
Both paths must be indistinguishable to a host: the same values bit for bit, the same statuses,
the same log messages.
"""

from __future__ import annotations

import gc
import math

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2LastSuccessfulTime

import fmus.slavekit as slavekit

FMI2_DISCARD, FMI2_ERROR, FMI2_FATAL = 2, 3, 4
DIRECT = "robocosim FMU loader: direct calls into the slave"
FORWARDED = "robocosim FMU loader: every call through pythonfmu"

# FMU -> (step, values set in initialization mode, inputs driven every step, outputs read)
CASES = {
    "Robot3Dof": (1e-3, {"q0[2]": 0.1}, ["tau[1]", "tau[2]", "tau_d[3]"],
                  ["q[1]", "q[2]", "q[3]", "dq[2]", "v[3]"]),
    "SineSource": (1e-3, {"qd_frequency[1]": 1.0, "tau_d_amplitude[3]": 50.0}, [],
                   ["qd[1]", "dqd[2]", "ddqd[3]", "tau_d[3]"]),
    "NdlcController": (1e-4, {}, ["q[1]", "dq[2]", "qd[3]"],
                       ["tau[1]", "tau[2]", "tau[3]", "s[1]", "v_hat[2]", "delta_hat[3]"]),
    "LndController": (1e-4, {}, ["q[1]", "dq[2]", "qd[3]"], ["tau[1]", "tau[2]", "phi_hat[3]"]),
}  # fmt: skip


def _paths(inst) -> list[str]:
    return [m for _, _, m in inst.log if m in (DIRECT, FORWARDED)]


def _trajectory(open_fmu, name: str, label: str, steps: int = 60) -> list[list[float]]:
    h, start, inputs, outputs = CASES[name]
    inst = open_fmu(name, label)
    inst.initialize(**start)
    rows = []
    for k in range(steps):
        # inputs that change every step, through one batched fmi2SetReal
        inst.slave.setReal([inst.vr[n] for n in inputs],
                           [0.3 * math.sin(0.05 * k + i) for i in range(len(inputs))])
        rows.append(inst.get(*outputs) + [float(v) for v in inst.slave.getBoolean(
            [v for n, v in inst.vr.items() if n.startswith("limit_violation")])])
        inst.step(h)
    rows.append(inst.get(*outputs))
    assert inst.slave.getRealStatus(fmi2LastSuccessfulTime) == pytest.approx(steps * h, abs=1e-12)
    return rows, _paths(inst)


@pytest.mark.parametrize("name", list(CASES))
def test_direct_calls_equal_the_calls_through_pythonfmu(open_fmu, monkeypatch, name) -> None:
    direct, paths_on = _trajectory(open_fmu, name, "direct")
    monkeypatch.setenv("ROBOCOSIM_FMU_FAST_PATH", "0")
    forwarded, paths_off = _trajectory(open_fmu, name, "forwarded")
    assert paths_on == [DIRECT] and paths_off == [FORWARDED]
    assert direct == forwarded  # bit for bit
    assert direct[0] != direct[-1]


def test_reset_takes_the_new_slave_object(open_fmu) -> None:
    inst = open_fmu("Robot3Dof")

    def run() -> list[float]:
        inst.initialize(**{"q0[2]": 0.2})
        inst.slave.setReal([inst.vr["tau[2]"]], [5.0])
        for _ in range(20):
            inst.step(1e-3)
        return inst.get("q[2]", "dq[2]")

    first = run()
    inst.slave.reset()  # pythonfmu builds a new slave object
    inst.time = 0.0
    second = run()
    assert first == second and first[0] != 0.2
    assert _paths(inst) == [DIRECT, DIRECT]


def _fmu_slave_kit_class(open_fmu, name: str) -> type:
    """The slave kit's base class as the FMU ``name`` runs it: its own copy, not this process'."""
    probe = open_fmu(name, "probe")
    slave = next(o for o in gc.get_objects()
                 if type(o).__name__ == name and getattr(o, "instance_name", None) == "probe")
    base = next(c for c in type(slave).__mro__ if c.__name__ == slavekit.RobocosimSlave.__name__)
    probe.free()
    return base


@pytest.mark.parametrize("fast", ["1", "0"])
def test_an_exception_in_the_slave_is_fatal_with_its_message(open_fmu, monkeypatch, fast) -> None:
    monkeypatch.setenv("ROBOCOSIM_FMU_FAST_PATH", fast)

    def broken(self, current_time: float, step_size: float) -> bool:
        raise ZeroDivisionError("injected failure in do_step")

    # patched before the instance is created: the loader binds do_step when it attaches
    monkeypatch.setattr(_fmu_slave_kit_class(open_fmu, "SineSource"), "do_step", broken)
    inst = open_fmu("SineSource")
    inst.initialize()
    with pytest.raises(FMICallException) as info:
        inst.step(1e-3)
    assert info.value.status == FMI2_FATAL
    assert any(st == FMI2_FATAL and "injected failure in do_step" in m for st, _, m in inst.log)
    # the instance is beyond repair: later calls say so instead of touching the slave
    with pytest.raises(FMICallException) as info:
        inst.get("qd[1]")
    assert info.value.status == FMI2_FATAL
    inst.free()
    gc.collect()  # pythonfmu's double release after an exception would crash here


@pytest.mark.parametrize("fast", ["1", "0"])
def test_errors_logged_by_the_slave_give_fmi2error(open_fmu, monkeypatch, fast) -> None:
    monkeypatch.setenv("ROBOCOSIM_FMU_FAST_PATH", fast)
    inst = open_fmu("Robot3Dof", logging=False)
    inst.initialize()
    with pytest.raises(FMICallException) as info:
        inst.slave.setReal([inst.vr["tau[1]"], inst.vr["tau[2]"]], [1.0, math.inf])
    assert info.value.status == FMI2_ERROR
    assert any(st == FMI2_ERROR and "'tau[2]'" in m for st, _, m in inst.log), inst.log
    with pytest.raises(FMICallException) as info:
        inst.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.0)
    assert info.value.status == FMI2_ERROR  # refused step: the slave's error wins over Discard
    inst.step(1e-3)  # still usable
