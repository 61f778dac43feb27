"""One sweep case: a full co-simulation of a base scenario with the case's overrides.

:func:`run_case` runs on a worker (in the worker process or in its case child,
:mod:`runner.sweep.host`) and returns the case's record with the Table 3 metrics of
``e = plant.q - source.qd`` computed online over the sweep's window.
"""

from __future__ import annotations

import importlib
import math
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from runner.errors import InputError
from runner.study.observers import TrackingObserver
from runner.study.roles import Roles
from runner.sweep.config import CaseSpec

#: The default case runner, as ``module:function`` (resolved on the worker).
DEFAULT_RUNNER = "runner.sweep.case:run_case"
CaseRunner = Callable[[CaseSpec], dict[str, Any]]
RunnerRef = str | CaseRunner
JOINTS = (1, 2, 3)
#: Leading columns of the results table (the paper's three joints; a case with more joints
#: adds its further columns after them); parameters and other fields follow.
METRIC_COLUMNS = [f"ma_deg[{j}]" for j in JOINTS] + [f"rms_deg[{j}]" for j in JOINTS]
#: Case runner references of earlier releases, still found in sweep folders.
LEGACY_RUNNERS = {"runner.sweep:run_case": DEFAULT_RUNNER}


#: Fewest samples in a case's metrics window for its metrics to count (a case whose varied
#: ``simulation.stop`` ends at the window's start would report the error of one sample).
MIN_WINDOW_SAMPLES = 10


def metric_columns(obs: TrackingObserver) -> dict[str, float]:
    """``ma_deg[j]`` and ``rms_deg[j]`` (degrees) of an observer; empty if its window was empty."""
    m = obs.metrics_deg()
    if m is None:
        return {}
    out = {f"ma_deg[{i + 1}]": float(x) for i, x in enumerate(m[0])}
    out.update({f"rms_deg[{i + 1}]": float(x) for i, x in enumerate(m[1])})
    return out


def run_case(case: CaseSpec) -> dict[str, Any]:
    """Run one case as a full co-simulation and return its record (never raises).

    Parameters
    ----------
    case
        The case: base scenario, overrides, horizon, step, window, log file, FMU folder.

    Returns
    -------
    dict
        ``status`` (``"ok"``; ``"terminated"``: an FMU ended the run early, FMI 2.0 section
        4.2.3, with ``terminated_by`` and ``last_successful_time``, and the metrics only if
        the run covered the whole metrics window; ``"failed"``; or ``"interrupted"``: not
        saved), ``error``, the metrics columns (:data:`METRIC_COLUMNS`), ``samples``,
        ``t_end``, ``steps``, ``sim_wall_s`` (stepping time), ``limit_violations`` and ``log``.
    """
    from runner.api import Scenario, load_scenario
    from runner.study.tracked import run_tracked

    rec: dict[str, Any] = {"status": "failed", "error": None}
    try:
        if case.scenario_text:
            sc = Scenario(
                tomllib.loads(case.scenario_text), Path(case.scenario), case.scenario_text
            )
        else:  # an SSP system (or a case of an earlier release, without the text)
            sc = load_scenario(case.load_from or case.scenario)
        # The log is written in this process: a sweep already keeps every core busy.
        done = run_tracked(
            sc, fmu_dir=case.fmu_dir, overrides=case.overrides, stop=case.stop,
            step=case.step, decimation=case.decimation, log_file=case.log_file,
            window=case.window if case.window is not None else "last10",
            roles=Roles(plant=f"{case.plant}.q", reference=f"{case.reference}.qd",
                        speed=f"{case.plant}.dq"),
            writer_process=False,
        )  # fmt: skip
    except InputError as exc:
        rec["error"] = f"bad case: {exc}"
        return rec
    except Exception as exc:  # a case must never take the sweep down
        rec["error"] = f"{type(exc).__name__}: {exc}"
        return rec
    system, result, obs, window = done.system, done.result, done.tracker, done.window
    assert obs is not None and window is not None
    fmus = ";".join(
        f"{n}={i.fmu.model_name}:{i.fmu.sha256[:12]}" for n, i in system.instances.items()
    )
    rec.update(
        status=result.status,
        error=result.error,
        t_end=result.t_end,
        steps=result.steps,
        sim_wall_s=result.wall_time,
        limit_violations=result.limit_violations,
        log=str(result.log_path) if result.log_path else None,
        samples=obs.samples,
        step=system.step,
        fmus=fmus,
    )
    if result.status == "terminated":  # not a failure (as for robocosim run)
        rec.update(terminated_by=result.terminated_by,
                   last_successful_time=result.last_successful_time)
        if result.t_end_ns < round(window[1] * 1e9):
            return rec  # ended before the window's end: its error over part of it is no metric
    if result.status in ("ok", "terminated"):
        metrics = metric_columns(obs)
        if not metrics:
            rec.update(
                status="failed",
                error=f"no sample in the metrics window [{window[0]}, {window[1]}] s",
            )
        elif obs.samples < MIN_WINDOW_SAMPLES:  # an RMS of one sample is no metric
            rec.update(
                status="failed",
                error=f"only {obs.samples} sample(s) in the metrics window [{window[0]}, "
                f"{window[1]}] s (at least {MIN_WINDOW_SAMPLES}); the run ends at "
                f"t = {result.t_end:g} s: lengthen it or move the window",
            )
        elif not all(math.isfinite(v) for v in metrics.values()):
            rec.update(status="failed", error="non-finite metrics")
        else:
            rec.update(metrics)
    return rec


def resolve_runner(ref: RunnerRef) -> CaseRunner:
    """A case runner from a callable or a ``"module:function"`` reference."""
    if callable(ref):
        return ref
    module, sep, name = LEGACY_RUNNERS.get(str(ref), str(ref)).partition(":")
    if not sep:
        raise ValueError(f"case runner {ref!r}: expected 'module:function'")
    fn = getattr(importlib.import_module(module), name)
    if not callable(fn):
        raise ValueError(f"case runner {ref!r} is not callable")
    return fn
