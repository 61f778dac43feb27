"""Each FMU simulated alone with ``fmpy.simulate_fmu`` equals the math called directly.

fmpy's co-simulation loop (``fmpy.simulation.simulateCS``) is: apply the inputs at t0, exit
initialization, record; then for each step apply the inputs at t_k, ``doStep(t_k, h)``, record
at t_{k+1} (with the inputs of t_k still set). The direct replicas below follow that sequence.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu

from controller import (
    LndController,
    LndParams,
    NdlcController,
    NdlcParams,
    PidController,
    PidParams,
)
from controller.signals import SineVector
from plant import RobotParams, RobotPlant

TOL = 1e-12


def _input_table(names: list[str], t: np.ndarray, fn) -> np.ndarray:
    table = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    table["time"] = t
    for j, name in enumerate(names):
        table[name] = fn(j, t)
    return table


def _vec(row: np.void, name: str) -> tuple[float, float, float]:
    return (float(row[f"{name}[1]"]), float(row[f"{name}[2]"]), float(row[f"{name}[3]"]))


def _assert_close(actual: np.ndarray, expected: np.ndarray, what: str) -> None:
    err = np.max(np.abs(np.asarray(actual, float) - np.asarray(expected, float)))
    assert err <= TOL, f"{what}: max deviation {err:.3e} > {TOL}"


def test_sine_source_equals_sine_vector(built_fmus: dict[str, Path]) -> None:
    h, n = 1e-3, 300
    # Case 2 of the paper: f = 1, 0.3, 0.7 Hz and tau_d3 = 10 + 50 sin(4 pi t).
    start = {
        "qd_frequency[1]": 1.0,
        "qd_frequency[2]": 0.3,
        "qd_frequency[3]": 0.7,
        "qd_phase[2]": 0.25,
        "tau_d_amplitude[3]": 50.0,
        "tau_d_frequency[3]": 2.0,
        "tau_d_offset[3]": 10.0,
    }
    result = simulate_fmu(
        str(built_fmus["SineSource"]), stop_time=n * h, step_size=h, output_interval=h,
        start_values=start,
    )  # fmt: skip
    assert len(result) == n + 1
    amp = math.radians(50.0)
    ref = SineVector((amp,) * 3, (1.0, 0.3, 0.7), phase=(0.0, 0.25, 0.0))
    dist = SineVector((0.0, 0.0, 50.0), (0.0, 0.0, 2.0), offset=(0.0, 0.0, 10.0))
    # The FMU's clock after doStep(t_k, h) is t_k + h, t_k = k h as fmpy computes it.
    times = [0.0] + [k * h + h for k in range(n)]
    expected = {name: [] for name in ("qd", "dqd", "ddqd", "tau_d")}
    for t in times:
        y, dy, ddy = ref.evaluate(t)
        expected["qd"].append(y)
        expected["dqd"].append(dy)
        expected["ddqd"].append(ddy)
        expected["tau_d"].append(dist.evaluate(t)[0])
    for name, values in expected.items():
        got = [_vec(row, name) for row in result]
        _assert_close(got, values, name)
    tau_d3 = np.array([row["tau_d[3]"] for row in result])
    assert tau_d3.max() == pytest.approx(60.0, abs=1e-3)  # 10 + 50 at the sine's peaks


def test_robot_equals_robot_plant(built_fmus: dict[str, Path]) -> None:
    h, n = 1e-3, 200
    t = np.arange(n + 1) * h
    names = [f"tau[{i}]" for i in (1, 2, 3)] + [f"tau_d[{i}]" for i in (1, 2, 3)]
    table = _input_table(
        names, t, lambda j, t: (5.0 + 3 * j) * np.sin((j + 1) * 7.0 * t) + (j == 5) * 10.0
    )
    start = {"q0[2]": 0.2, "dq0[3]": -0.5, "max_step": 2.5e-4}
    result = simulate_fmu(
        str(built_fmus["Robot3Dof"]), stop_time=n * h, step_size=h, output_interval=h,
        input=table, start_values=start,
    )  # fmt: skip
    plant = RobotPlant(RobotParams(), q0=(0.0, 0.2, 0.0), dq0=(0.0, 0.0, -0.5), max_step=2.5e-4)

    def u(k: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        row = table[k]
        return _vec(row, "tau"), _vec(row, "tau_d")

    expected = []
    for k in range(n + 1):
        if k > 0:
            plant.step(h, *u(k - 1))
        tau, tau_d = u(max(k - 1, 0))
        expected.append(
            (*plant.q, *plant.dq, *plant.lumped_term(tau, tau_d, (1.0, 1.0, 1.0)),
             *map(float, plant.joint_limit_violation()))
        )  # fmt: skip
    got = [
        (*_vec(r, "q"), *_vec(r, "dq"), *_vec(r, "v"), *map(float, _vec(r, "limit_violation")))
        for r in result
    ]
    _assert_close(got, expected, "Robot3Dof outputs")
    assert abs(result[-1]["q[2]"] - 0.2) > 1e-3  # the plant really moved


CONTROLLERS = {
    "PidController": (PidController, PidParams, ()),
    "LndController": (LndController, LndParams, ("phi_hat", "nn_out", "z")),
    "NdlcController": (NdlcController, NdlcParams, ("s", "v_hat", "delta_hat", "sigma", "tau_c")),
}


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_controller_equals_math(built_fmus: dict[str, Path], name: str) -> None:
    cls, params_cls, diagnostics = CONTROLLERS[name]
    h, n = 1e-4, 150
    t = np.arange(n + 1) * h
    signals = ("q", "dq", "qd", "dqd", "ddqd")
    names = [f"{s}[{i}]" for s in signals for i in (1, 2, 3)]

    def fn(j: int, t: np.ndarray) -> np.ndarray:
        signal, joint = divmod(j, 3)
        base = 0.3 * np.sin((joint + 1) * 2.0 * t + 0.1 * signal)
        return base + (0.05 * (joint + 1) if signal == 0 else 0.0)  # q - qd != 0

    table = _input_table(names, t, fn)
    result = simulate_fmu(
        str(built_fmus[name]), stop_time=n * h, step_size=h, output_interval=h, input=table
    )
    ctrl = cls(params_cls())

    def u(k: int) -> list[tuple[float, float, float]]:
        return [_vec(table[k], s) for s in signals]

    outputs = ("tau", *diagnostics)
    expected = []
    for k in range(n + 1):
        if k > 0:
            ctrl.compute(*u(k - 1))
            ctrl.advance(h)
        tau = ctrl.compute(*u(max(k - 1, 0)))
        diag = ctrl.diagnostics()
        expected.append([*tau, *(x for d in diagnostics for x in diag[d])])
    got = [[x for o in outputs for x in _vec(r, o)] for r in result]
    _assert_close(got, expected, f"{name} outputs")
    assert np.max(np.abs(np.array(got)[:, :3])) > 1e-3  # a real, non-zero torque
