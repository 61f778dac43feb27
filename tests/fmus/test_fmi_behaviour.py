"""FMI behaviour of the five FMUs through raw FMI 2.0 calls (fmpy's FMU2Slave).

Independent instances, re-instantiation, parameters through start values, non-finite values
(fmi2Error naming the variable, the instance survives) and fmi2Get/SetFMUstate.
"""

from __future__ import annotations

import math

import pytest
from fmpy.fmi1 import FMICallException

FMI2_ERROR = 3
ALL = ["Robot3Dof", "SineSource", "PidController", "LndController", "NdlcController"]
CONTROLLER_INPUTS = {"q[1]": 0.1, "q[2]": -0.05, "qd[3]": 0.2, "dq[1]": 0.3, "dqd[2]": -0.1}


def _error_messages(inst) -> list[str]:
    return [msg for status, _, msg in inst.log if status == FMI2_ERROR]


def test_pid_kp_doubling_doubles_proportional_torque(open_fmu) -> None:
    # At t0 the integral is zero; with dq = dqd the torque is -Kp e.
    a = open_fmu("PidController", "a")
    b = open_fmu("PidController", "b")
    a.initialize(**{"q[1]": 0.1})
    b.initialize(**{"q[1]": 0.1, "kp[1]": 1400.0})
    (tau_a,) = a.get("tau[1]")
    (tau_b,) = b.get("tau[1]")
    assert tau_a == pytest.approx(-700.0 * 0.1, rel=1e-15)
    assert tau_b == pytest.approx(2.0 * tau_a, rel=1e-15)
    # the two instances in one process stay independent over steps
    for _ in range(10):
        a.step(1e-3)
        b.step(1e-3)
    assert a.get("tau[1]")[0] != b.get("tau[1]")[0]
    assert a.get("tau[2]") == b.get("tau[2]")  # joint 2 has the same gains in both


def test_two_plants_with_different_masses_differ(open_fmu) -> None:
    light = open_fmu("Robot3Dof", "light")
    heavy = open_fmu("Robot3Dof", "heavy")
    light.initialize(**{"tau[3]": 1.0})
    heavy.initialize(**{"tau[3]": 1.0, "masses[3]": 4.0})
    for _ in range(20):
        light.step(1e-3)
        heavy.step(1e-3)
    (q3_light,) = light.get("q[3]")
    (q3_heavy,) = heavy.get("q[3]")
    assert q3_light != q3_heavy
    assert abs(q3_heavy) < abs(q3_light)  # same torque, more inertia: less motion


def test_instantiate_free_instantiate_again(open_fmu) -> None:
    first = open_fmu("NdlcController", "first")
    first.initialize(**CONTROLLER_INPUTS)
    reference = first.get("tau[1]", "tau[2]", "tau[3]")
    first.step(1e-4)
    first.free()
    again = open_fmu("NdlcController", "again")
    again.initialize(**CONTROLLER_INPUTS)
    assert again.get("tau[1]", "tau[2]", "tau[3]") == reference


@pytest.mark.parametrize("name", ALL)
def test_outputs_valid_right_after_initialization(open_fmu, name: str) -> None:
    inst = open_fmu(name)
    inst.initialize(**(CONTROLLER_INPUTS if name.endswith("Controller") else {}))
    outputs = [v.name for v in inst.md.modelVariables
               if v.causality == "output" and v.type == "Real"]  # fmt: skip
    values = inst.get(*outputs)
    assert all(math.isfinite(v) for v in values)
    assert not _error_messages(inst)
    if name == "SineSource":
        assert inst.get("dqd[1]")[0] > 0  # d/dt of A sin(2 pi f t) at t = 0 is 2 pi f A


@pytest.mark.parametrize(
    ("name", "variable", "value"),
    [
        ("NdlcController", "q[2]", math.nan),
        ("PidController", "dqd[3]", math.inf),
        ("Robot3Dof", "tau_d[1]", -math.inf),
    ],
)
def test_non_finite_input_is_fmi2error_naming_the_variable(open_fmu, name, variable, value):
    inst = open_fmu(name)
    inst.initialize()
    before = inst.get(variable)
    with pytest.raises(FMICallException) as info:
        inst.slave.setReal([inst.vr[variable]], [value])
    assert info.value.status == FMI2_ERROR
    assert any(f"'{variable}'" in msg for msg in _error_messages(inst)), inst.log
    # the value was rejected and the instance still works
    assert inst.get(variable) == before
    inst.step(1e-4)
    assert all(math.isfinite(v) for v in inst.get(inst.md.modelVariables[0].name))


@pytest.mark.parametrize(
    ("name", "variable"), [("PidController", "kp[1]"), ("Robot3Dof", "g0"),
                           ("NdlcController", "rbf_tau_range")]
)  # fmt: skip
def test_non_finite_parameter_is_fmi2error_naming_the_variable(open_fmu, name, variable):
    inst = open_fmu(name)
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    with pytest.raises(FMICallException) as info:
        inst.slave.setReal([inst.vr[variable]], [math.nan])
    assert info.value.status == FMI2_ERROR
    assert any(f"'{variable}'" in msg for msg in _error_messages(inst)), inst.log
    inst.slave.exitInitializationMode()  # the default value was kept: initialization works


def test_invalid_parameter_combination_fails_initialization_with_error(open_fmu) -> None:
    inst = open_fmu("Robot3Dof")
    inst.slave.setupExperiment(startTime=0.0)
    inst.slave.enterInitializationMode()
    inst.set_values({"masses[2]": -1.0})
    with pytest.raises(FMICallException) as info:
        inst.slave.exitInitializationMode()
    assert info.value.status == FMI2_ERROR
    assert any("masses" in msg for msg in _error_messages(inst)), inst.log


def test_parameter_change_after_initialization_is_refused(open_fmu) -> None:
    inst = open_fmu("PidController")
    inst.initialize(**{"q[1]": 0.1})
    with pytest.raises(FMICallException) as info:
        inst.set_values({"kp[1]": 1.0})
    assert info.value.status == FMI2_ERROR
    assert inst.get("tau[1]")[0] == pytest.approx(-70.0)


def _drive(inst, name: str, k: int) -> None:
    """Time-varying inputs so that the internal state matters."""
    if name == "Robot3Dof":
        inst.set_values({"tau[1]": 2.0 * math.sin(0.05 * k), "tau[2]": 15.0, "tau[3]": -3.0})
    elif name != "SineSource":
        inst.set_values({"q[1]": 0.1 * math.sin(0.03 * k), "qd[2]": 0.2, "dqd[3]": 0.1,
                         "dq[2]": 0.01 * k})  # fmt: skip


@pytest.mark.parametrize("name", ALL)
def test_get_set_fmu_state_replays_identically(open_fmu, name: str) -> None:
    assert open_fmu(name, "probe").md.coSimulation.canGetAndSetFMUstate
    h = 1e-4
    inst = open_fmu(name)
    inst.initialize()
    outputs = [v.name for v in inst.md.modelVariables
               if v.causality == "output" and v.type == "Real"]  # fmt: skip
    for k in range(30):  # build up some state (integrals, weights, observer)
        _drive(inst, name, k)
        inst.step(h)
    state = inst.slave.getFMUstate()
    t_saved = inst.time

    def run() -> list[list[float]]:
        rows = []
        for k in range(30, 130):
            _drive(inst, name, k)
            inst.step(h)
            rows.append(inst.get(*outputs))
        return rows

    first = run()
    inst.slave.setFMUstate(state)
    inst.time = t_saved
    second = run()
    inst.slave.freeFMUstate(state)
    assert first == second
    assert first[0] != first[-1]  # the 100 steps changed the outputs
    assert not _error_messages(inst)


def test_refused_step_is_fmi2error_with_a_message(open_fmu) -> None:
    inst = open_fmu("Robot3Dof")
    inst.initialize()
    with pytest.raises(FMICallException) as info:
        inst.slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=-1e-3)
    assert info.value.status == FMI2_ERROR
    assert any("step size" in msg for msg in _error_messages(inst)), inst.log
    inst.step(1e-3)  # still usable


def test_warnings_and_errors_reach_the_host_even_with_logging_off(open_fmu) -> None:
    inst = open_fmu("PidController", logging=False)
    inst.initialize()
    with pytest.raises(FMICallException):
        inst.slave.setReal([inst.vr["q[1]"]], [math.nan])
    assert any("'q[1]'" in msg for msg in _error_messages(inst))


def test_string_parameter_with_choices(open_fmu) -> None:
    md_names = {v.name: v for v in open_fmu("NdlcController", "probe").md.modelVariables}
    leakage = md_names["leakage"]
    assert leakage.type == "String" and leakage.start == "explicit"
    bad = open_fmu("NdlcController", "bad")
    bad.slave.setupExperiment(startTime=0.0)
    bad.slave.enterInitializationMode()
    with pytest.raises(FMICallException) as info:
        bad.set_values({"leakage": "sideways"})
    assert info.value.status == FMI2_ERROR
    assert any("'leakage'" in msg and "explicit" in msg for msg in _error_messages(bad))
    bad.slave.exitInitializationMode()
    # a valid choice is accepted and changes the controller (implicit leakage: other weights)
    explicit = open_fmu("NdlcController", "explicit")
    implicit = open_fmu("NdlcController", "implicit")
    explicit.initialize(**CONTROLLER_INPUTS)
    implicit.initialize(**CONTROLLER_INPUTS, leakage="implicit")
    assert not _error_messages(implicit)
    for _ in range(20):
        explicit.step(1e-4)
        implicit.step(1e-4)
    assert explicit.get_vector("tau") != implicit.get_vector("tau")
