"""The closed loop through the FMUs equals the direct in-process loop (same math, order, hold)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from runner.api import load_scenario, run

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


class QRecorder:
    """Records plant.q and ctrl.tau at every step."""

    def start(self, ex) -> None:
        self.ex = ex
        slots = ex.layout.slots
        self.iq = [slots["plant"][f"q[{i}]"] for i in (1, 2, 3)]
        self.it = [slots["ctrl"][f"tau[{i}]"] for i in (1, 2, 3)]
        self.q = [ex.state[self.iq].tolist()]
        self.tau = [ex.state[self.it].tolist()]

    def step(self, k: int, t_ns: int) -> None:
        s = self.ex.state
        self.q.append(s[self.iq].tolist())
        self.tau.append(s[self.it].tolist())

    def finish(self, ex, result) -> None:
        pass


def _controller(name: str):
    import controller

    return {"pid": controller.PidController, "lnd": controller.LndController,
            "ndlc": controller.NdlcController}[name]()


@pytest.mark.parametrize(("case", "ctrl"),
                         [(1, "pid"), (2, "pid"), (1, "lnd"), (1, "ndlc")])
def test_cosimulation_equals_direct_loop(built_fmus: dict[str, Path], case: int, ctrl: str) -> None:
    from controller import paper_disturbance, paper_reference
    from plant import RobotPlant
    from runner.direct import run_direct

    stop = 2.0 if case == 1 else 0.5
    sc = load_scenario(SCENARIOS / f"case{case}_{ctrl}.toml")
    sc.fmu_dir = Path(built_fmus["Robot3Dof"]).parent
    sc.stop = stop
    rec = QRecorder()
    result = run(sc, log=None, observers=[rec])
    assert result.ok, result.error
    h = result.t_end / result.steps
    direct = run_direct(_controller(ctrl), RobotPlant(), paper_reference(case),
                        paper_disturbance(case), float(sc.step), stop)
    q = np.asarray(rec.q)
    assert q.shape == direct.q.shape, (q.shape, direct.q.shape, h)
    err = np.max(np.abs(q - direct.q))
    assert err <= 1e-9, f"max |q_cosim - q_direct| = {err:.3e} rad"
    assert np.max(np.abs(np.asarray(rec.tau) - direct.tau)) <= 1e-6
