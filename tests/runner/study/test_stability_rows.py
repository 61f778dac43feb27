"""The step study's rows: derived from the presets of controller.params, and what they set
reaches the controller FMU of a run."""

import dataclasses
import json

from controller.params import LndParams, NdlcParams, changed_fields
from runner.log.reader import LogReader
from runner.study.reproduce import run_one, stability_job
from runner.study.stability_rows import DEFAULT_STABILITY_STEPS, stability_rows


def _rows():
    return {r.label: r for r in stability_rows()}


def test_one_shipped_row_per_controller_then_the_presets():
    rows = stability_rows()
    assert [r.label for r in rows] == ["PID", "LND", "LND, torque_lowpass = 2", "NDLC",
                                       "NDLC slow-sampling"]  # fmt: skip
    assert {r.controller for r in rows if r.shipped} == {"pid", "lnd", "ndlc"}
    assert dict(_rows()["NDLC slow-sampling"].params) == changed_fields(NdlcParams.slow_sampling())
    assert dict(_rows()["LND, torque_lowpass = 2"].params) == {"torque_lowpass": 2.0}
    assert _rows()["NDLC"].overrides("ctrl") == {}
    assert DEFAULT_STABILITY_STEPS[-1] == 5e-3 and list(DEFAULT_STABILITY_STEPS) == sorted(
        DEFAULT_STABILITY_STEPS)


def test_a_changed_preset_changes_its_row(monkeypatch):
    def ndlc_preset(cls, **changes):
        return dataclasses.replace(NdlcParams(), torque_lowpass=5.0, sgn_width=0.01)

    def lnd_preset(cls, **changes):
        return dataclasses.replace(LndParams(), torque_lowpass=4.0)

    monkeypatch.setattr(NdlcParams, "slow_sampling", classmethod(ndlc_preset))
    monkeypatch.setattr(LndParams, "slow_sampling", classmethod(lnd_preset))
    rows = _rows()
    assert rows["NDLC slow-sampling"].overrides("ctrl") == {"ctrl.sgn_width": 0.01,
                                                            "ctrl.torque_lowpass": 5.0}
    assert rows["LND, torque_lowpass = 4"].overrides("c") == {"c.torque_lowpass": 4.0}


def test_the_option_row_reaches_the_ndlc_fmu(built_fmus, tmp_path):
    """At h = 1 ms the shipped NDLC diverges within milliseconds; the slow-sampling row's run
    stays bounded, and its log records the preset's values as the FMU's start values."""
    fmu_dir = next(iter(built_fmus.values())).parent
    rows = _rows()
    out = {}
    for label in ("NDLC", "NDLC slow-sampling"):
        kw = stability_job(rows[label], 1, 1e-3, fmu_dir, stop_time=0.1, window=(0.05, 0.1))
        kw["log_path"] = tmp_path / f"{label}.mcap"
        out[label] = run_one(**kw)
    shipped, slow = out["NDLC"], out["NDLC slow-sampling"]
    assert shipped.status != "ok" and shipped.sim_time < 0.05, shipped.line()
    assert slow.status == "ok" and slow.setting == "NDLC slow-sampling", slow.line()
    preset = changed_fields(NdlcParams.slow_sampling())
    assert preset and slow.overrides == {f"ctrl.{k}": v for k, v in preset.items()}
    meta = LogReader(slow.log_path).metadata()["robocosim.fmu.ctrl"]
    start = json.loads(meta["start_values"])
    assert {k: start[k] for k in preset} == preset
    assert "case 1 NDLC slow-sampling h = 1 ms: ok" in slow.line()
