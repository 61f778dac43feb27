"""Reproduce the paper's Section IV through the FMUs and the master, into ``results/``.

Six co-simulations (cases 1 and 2 x PID, LND, NDLC) run in parallel processes from the
scenarios in ``scenarios/``, each logging to MCAP under a runs folder. The logs alone then give
Table 3 (``table3.md``/``.csv``), the figures and the report. ``--stability`` adds the
sampling-step study; the PID amplitude study always runs (it is cheap).
"""

from __future__ import annotations

import json
import math
import os
import pickle
import platform
import select
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from runner import proc
from runner.errors import InputError, RunError
from runner.study.metrics import PAPER_WINDOW, TrackingMetrics, tracking_metrics
from runner.study.paper import CASES, CONTROLLERS
from runner.study.stability_rows import StabilityRow

REPO_ROOT = Path(__file__).resolve().parents[2]
SCENARIO_DIR = REPO_ROOT / "scenarios"
AMPLITUDES_DEG = (40.0, 50.0, 60.0)


@dataclass
class RunOutcome:
    """What one co-simulation of the study produced."""

    case: int
    controller: str
    scenario: str
    log_path: Path | None
    status: str
    error: str | None
    steps: int
    sim_time: float
    wall_time: float
    step: float
    overrides: dict[str, Any] = field(default_factory=dict)
    online: tuple | None = None  # (MA, RMS) in degrees from the TrackingObserver, if used
    max_abs_q: float = math.nan
    stop_time: float = math.nan  # the horizon (s) the run was asked to simulate
    job: int = -1  # its index among the command's runs
    diverged_at: float | None = None  # s, when the tracker stopped it as unbounded
    phase: str = "main"
    #: the step study's row (:mod:`runner.study.stability_rows`); default: the controller
    setting: str = ""

    def __post_init__(self) -> None:
        if not self.setting:
            self.setting = self.controller.upper()

    @property
    def label(self) -> str:
        """``case 1 NDLC slow-sampling h = 1 ms`` (and the amplitude study's A)."""
        amp = self.overrides.get("source.qd_amplitude")
        extra = f", A = {math.degrees(amp[0]):g} deg" if amp else ""
        return f"case {self.case} {self.setting} h = {self.step * 1e3:g} ms{extra}"

    def line(self) -> str:
        """One line saying how the run ended (for the progress display)."""
        what = f"{self.phase}: {self.label}" if self.phase != "main" else self.label
        if self.status == "ok":
            return (f"{what}: ok, {self.sim_time:.3g} s simulated in {self.wall_time:.1f} s "
                    f"(real-time factor {self.real_time_factor:.2f})")  # fmt: skip
        if self.phase == "step study":
            how = (f"diverged at t = {self.diverged_at:.6g} s" if self.diverged_at is not None
                   else f"stopped at t = {self.sim_time:.6g} s: {self.error}")  # fmt: skip
            return f"{what}: {how} (a result of the step study, not a failure)"
        return f"{what}: {self.status} at t = {self.sim_time:.6g} s: {self.error}"

    @property
    def real_time_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_time / self.wall_time if self.wall_time > 0 else math.inf


def scenario_path(case: int, controller: str) -> Path:
    """The scenario file of one cell of the study."""
    return SCENARIO_DIR / f"case{case}_{controller}.toml"


def controller_instance(case: int, controller: str) -> str:
    """The controller's instance in a scenario of the study (its ``[roles]``, e.g. ``ctrl``)."""
    from runner.api import load_scenario
    from runner.study.roles import derive_roles

    sc = load_scenario(scenario_path(case, controller))
    instances = sc.data.get("instances", {})
    models = {n: Path(str(spec.get("fmu", ""))).stem for n, spec in instances.items()}
    name = derive_roles(models, {}, sc.data.get("roles")).controller
    if name is None:
        raise InputError(f"{scenario_path(case, controller).name}: no controller instance "
                         '(declare it: [roles] controller = "INSTANCE")')  # fmt: skip
    return name


def scenario_step(case: int, controller: str) -> float:
    """The communication step (s) of a scenario of the study."""
    from runner.api import load_scenario

    return float(load_scenario(scenario_path(case, controller)).step)


def stability_job(
    row: StabilityRow,
    case: int,
    step: float,
    fmu_dir: Path,
    stop_time: float | None,
    window: tuple[float, float],
) -> dict[str, Any]:
    """The :func:`run_one` keywords of one cell of the step study (no log is written).

    The row's parameters go to the scenario's controller instance as overrides.
    """
    return {
        "case": case, "controller": row.controller, "log_path": None, "fmu_dir": fmu_dir,
        "stop_time": stop_time, "step": step, "track_window": window, "setting": row.label,
        "overrides": row.overrides(controller_instance(case, row.controller)),
    }  # fmt: skip


def log_period(case: int, controller: str) -> float:
    """Sample period (s) of a scenario's log: its step times its decimation (1 ms here)."""
    from runner.api import load_scenario

    sc = load_scenario(scenario_path(case, controller))
    dec = sc.data.get("logging", {}).get("decimation", 1)
    return float(sc.step) * int(dec)


def _log_rate() -> str:
    """How the main runs log, e.g. ``"1 kHz (every 10th step of h = 0.1 ms)"``."""
    rates = set()
    for c in CASES:
        for k in CONTROLLERS:
            from runner.api import load_scenario

            period = log_period(c, k)
            every = round(period / float(load_scenario(scenario_path(c, k)).step))
            hz = 1.0 / period
            rate = f"{hz / 1e3:g} kHz" if hz >= 1e3 else f"{hz:g} Hz"
            rates.add(f"{rate}: every {every}th step of h = {period / every * 1e3:g} ms"
                      if every > 1 else f"{rate}: every step")  # fmt: skip
    return "; ".join(sorted(rates))


def run_one(
    case: int,
    controller: str,
    log_path: Path | None,
    fmu_dir: Path,
    stop_time: float | None = None,
    step: float | None = None,
    overrides: dict[str, Any] | None = None,
    track_window: tuple[float, float] | None = None,
    job: int = -1,
    progress: Any = None,
    cancel: Any = None,
    setting: str = "",
) -> RunOutcome:
    """Run one cell of the study (in a worker process); never raises for a failed run.

    ``progress`` is a queue that gets ``(job, simulated seconds)`` while the run goes
    (:class:`runner.study.progress.RunReporter`); when the event ``cancel`` is set (Ctrl-C in
    the parent) the run ends as ``"interrupted"``, or does not start. ``setting`` names the
    step study's row (:mod:`runner.study.stability_rows`) the run belongs to.

    The online metrics take the communication points on the grid of the scenario's own log
    (:func:`log_period`), so that every table computes MA and RMS from the same samples as
    Table 3 does from the logs, whatever the step ``h`` of the run.
    """
    from runner.api import load_scenario
    from runner.study.progress import RunReporter
    from runner.study.tracked import run_tracked

    path = scenario_path(case, controller)
    if cancel is not None and cancel.is_set():
        return RunOutcome(case=case, controller=controller, scenario=path.name, log_path=None,
                          status="interrupted", error="interrupted (Ctrl-C)", steps=0,
                          sim_time=0.0, wall_time=0.0, step=step or math.nan, job=job,
                          setting=setting)  # fmt: skip
    done = run_tracked(
        load_scenario(path), fmu_dir=fmu_dir, overrides=overrides, stop=stop_time, step=step,
        log_file=log_path, window=track_window, sample_period=log_period(case, controller),
        observers=[RunReporter(progress, job, cancel)] if progress is not None else [],
    )  # fmt: skip
    res, tracker = done.result, done.tracker
    return RunOutcome(
        case=case, controller=controller, scenario=path.name,
        log_path=res.log_path, status=res.status, error=res.error, steps=res.steps,
        sim_time=res.t_end - res.t_start, wall_time=res.wall_time, step=done.system.step,
        overrides=dict(overrides or {}),
        online=tracker.metrics_deg() if tracker is not None else None,
        max_abs_q=tracker.max_abs_q if tracker is not None else math.nan,
        stop_time=(done.system.stop_ns - done.system.start_ns) / 1e9, job=job,
        diverged_at=tracker.diverged_at if tracker is not None else None, setting=setting,
    )  # fmt: skip


#: Relative wall time per step of each controller's closed loop (see timing.md).
_COST = {"ndlc": 3, "lnd": 2, "pid": 1}

#: Seconds the running co-simulations get to finish their logs after Ctrl-C or SIGTERM.
STOP_GRACE = 10.0


def _died(job: dict[str, Any], why: str) -> RunOutcome:
    return RunOutcome(case=job["case"], controller=job["controller"],
                      scenario=scenario_path(job["case"], job["controller"]).name,
                      log_path=job.get("log_path"), status="failed", error=why, steps=0,
                      sim_time=0.0, wall_time=0.0, step=job.get("step") or math.nan,
                      overrides=dict(job.get("overrides") or {}),
                      setting=job.get("setting", ""))  # fmt: skip


def run_many(
    jobs: list[dict[str, Any]],
    workers: int,
    on_done: Callable[[RunOutcome, int, int], None] | None = None,
    on_interrupt: Callable[[], None] | None = None,
) -> list[RunOutcome]:
    """Run :func:`run_one` for each keyword dict in ``jobs`` in child processes, in job order.

    The longest runs are started first (by the controller's cost per step), so that the pool
    does not end with one long run on one worker while the others idle. The workers are
    :class:`runner.proc.CallChild` processes (they end with this process). On Ctrl-C or
    SIGTERM (a KeyboardInterrupt here) the queued runs are dropped at once, the running ones
    are stopped with SIGTERM (each finishes its log as interrupted) and the interrupt goes on;
    ``on_interrupt`` runs first (it tells the runs already handed to a worker to stop).
    """
    if workers <= 1 or len(jobs) <= 1:
        out = []
        for i, kw in enumerate(jobs):
            out.append(run_one(**kw))
            if out[-1].status == "interrupted":
                raise KeyboardInterrupt
            if on_done:
                on_done(out[-1], i + 1, len(jobs))
        return out
    results: dict[int, RunOutcome] = {}
    queued = deque(sorted(range(len(jobs)),
                          key=lambda i: -_COST.get(jobs[i].get("controller"), 0)))
    busy: dict[proc.CallChild, int] = {}

    def start_next(child: proc.CallChild | None = None) -> None:
        if not queued:
            if child is not None:
                child.stop()
            return
        if child is None:
            child = proc.CallChild(name="a reproduce worker process")
        i = queued.popleft()
        child.submit(run_one, **jobs[i])
        busy[child] = i

    try:
        for _ in range(min(workers, len(jobs))):
            start_next()
        while busy:
            by_out = {c.proc.stdout: c for c in busy}
            ready, _, _ = select.select(list(by_out), [], [])
            for stream in ready:
                child = by_out[stream]
                i = busy.pop(child)
                try:
                    frame = child.recv()
                    if frame is not None and frame[0] == proc.READY:
                        child.ready = True
                        busy[child] = i
                        continue
                    if frame is None or frame[0] != proc.OK:
                        raise proc.ChildError(
                            frame[1].decode("utf-8", "replace") if frame else
                            f"the worker process died ({proc.describe_exit(child.stop())})")
                    results[i] = pickle.loads(frame[1])
                    if results[i].status == "interrupted":
                        raise KeyboardInterrupt
                except proc.ChildError as exc:
                    results[i] = _died(jobs[i], str(exc))
                    child.stop()
                    child = None
                if on_done:
                    on_done(results[i], len(results), len(jobs))
                start_next(child)
    except BaseException:
        queued.clear()
        if on_interrupt:
            on_interrupt()
        for child in busy:
            child.signal(signal.SIGTERM)
        for child in busy:
            child.stop(grace=STOP_GRACE)
        raise
    return [results[i] for i in range(len(jobs))]


def load_run_data(log_path: Path, case: int, controller: str):
    """Read what the report needs from one log (signals found by :mod:`runner.study.roles`)."""
    from runner.log.reader import LogReader
    from runner.study.figures import RunData
    from runner.study.roles import roles_of_log

    reader = LogReader(log_path)
    roles = roles_of_log(reader)
    if roles.plant is None or roles.reference is None or roles.controller is None:
        raise InputError(f"{log_path}: no plant, reference or controller found ({roles})")
    p, c = roles.plant_instance, roles.controller
    t, q = reader.signal(roles.plant)
    _, qd = reader.signal(roles.reference)
    _, tau = reader.signal(f"{c}.tau")
    fields = set(reader.fields(c))
    v = reader.signal(f"{p}.v")[1] if "v" in reader.fields(p) else None
    v_hat = reader.signal(f"{c}.v_hat")[1] if "v_hat" in fields else None
    delta_hat = reader.signal(f"{c}.delta_hat")[1] if "delta_hat" in fields else None
    return RunData(case=case, controller=controller, t=t, q=q, qd=qd, tau=tau, v=v,
                   v_hat=v_hat, delta_hat=delta_hat)  # fmt: skip


def _manager_ignoring_sigint(workers: int) -> tuple[Any, Any, Any]:
    """A progress queue and a cancel event the runs can share (and the manager, if any).

    A manager's queue and event can be passed to pool workers as arguments. The manager
    ignores SIGINT, so that after a Ctrl-C it still tells the queued runs not to start.
    """
    import multiprocessing
    import queue
    from multiprocessing.managers import SyncManager

    if workers <= 1:
        return queue.Queue(), threading.Event(), None
    manager = SyncManager(ctx=multiprocessing.get_context("spawn"))
    manager.start(signal.signal, (signal.SIGINT, signal.SIG_IGN))
    return manager.Queue(), manager.Event(), manager


def reproduce(
    out_dir: Path,
    runs_dir: Path,
    fmu_dir: Path,
    jobs: int | None = None,
    stop_time: float | None = None,
    window: tuple[float, float] = PAPER_WINDOW,
    stability: bool = False,
    stability_steps: tuple[float, ...] | None = None,
    amplitudes: tuple[float, ...] = AMPLITUDES_DEG,
    record_timing: bool = False,
    display: Any = None,
    native: bool = False,
) -> dict[str, Any]:
    """Run the study and write ``table3.md``/``.csv``, figures and the report into ``out_dir``.

    The wall times of the runs (machine-dependent) go to ``runs_dir/timing.md``, and into
    ``out_dir`` too only with ``record_timing``. Returns a summary dict (also written as
    ``out_dir/summary.json``); its ``counts`` say how many runs of each part ended how.
    ``native``: build and run the native (C) FMUs of :mod:`fmus.native_builder` (linux64)
    into ``fmu_dir`` instead of the pythonfmu ones.
    """
    from fmus.builder import BuildError, build_all
    from runner.study import report
    from runner.study.ct_reference import ct_reference_or_note
    from runner.study.progress import Job, StudyDisplay
    from runner.study.stability_rows import DEFAULT_STABILITY_STEPS, stability_rows

    workers = jobs or os.cpu_count() or 1
    if stop_time is not None and not window[1] <= stop_time:
        raise InputError(
            f"--window {window[0]:g}:{window[1]:g} ends after --stop-time {stop_time:g}; "
            "choose a window inside the horizon"
        )
    # Read before any run, so that a reference file that lacks what the study draws stops the
    # command now, not after the runs.
    ct_refs, ct_note = ct_reference_or_note() if stability else ({}, None)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs_dir.mkdir(parents=True, exist_ok=True)
    try:
        if native:
            from fmus.native_builder import build_native

            built = build_native(fmu_dir, platforms=("linux64",))
        else:
            built = build_all(fmu_dir)
    except BuildError as exc:
        raise RunError(f"cannot build the FMUs into {fmu_dir}: {exc}") from None
    kind = "native (C)" if native else "Python (pythonfmu)"
    print(f"{kind} FMUs ready in {fmu_dir} ({len(built)})", flush=True)

    # Every run of the command, known up front so that the display can count them and give
    # an ETA over all of them.
    def horizon(case: int, ctrl: str) -> float:
        if stop_time is not None:
            return stop_time
        from runner.api import load_scenario

        sim = load_scenario(scenario_path(case, ctrl)).simulation
        return float(sim.get("stop", 0.0)) - float(sim.get("start", 0.0))

    # The main runs also measure the errors online, so that the step study can take them as
    # the entries of the shipped settings at the scenarios' own step instead of running them
    # again.
    rows = stability_rows()
    shipped = {r.controller: r.label for r in rows if r.shipped}
    main_jobs = [
        {"case": c, "controller": k, "log_path": runs_dir / f"case{c}_{k}.mcap",
         "fmu_dir": fmu_dir, "stop_time": stop_time, "track_window": window,
         "setting": shipped.get(k, k.upper())}
        for c in CASES for k in CONTROLLERS
    ]  # fmt: skip
    amp_jobs = [
        {"case": c, "controller": "pid", "log_path": None, "fmu_dir": fmu_dir,
         "stop_time": stop_time, "track_window": window,
         "overrides": {"source.qd_amplitude": [math.radians(a)] * 3}}
        for c in CASES for a in amplitudes
    ]  # fmt: skip
    cells: list[tuple[str, int, float]] = []  # (setting, case, h)
    stab_jobs: list[dict[str, Any]] = []
    if stability:
        steps = stability_steps or DEFAULT_STABILITY_STEPS
        for row in rows:
            for c in CASES:
                for h in steps:
                    cells.append((row.label, c, h))
                    if row.shipped and h == scenario_step(c, row.controller):
                        continue  # a main run
                    stab_jobs.append(stability_job(row, c, h, fmu_dir, stop_time, window))
    phases = (("main", main_jobs), ("amplitude study", amp_jobs), ("step study", stab_jobs))
    listing: list[Job] = []
    for phase, group in phases:
        for kw in group:
            kw["job"] = len(listing)
            name = kw.get("setting") or kw["controller"].upper()
            listing.append(Job(
                label=f"case {kw['case']} {name}", phase=phase,
                step=kw.get("step") or scenario_step(kw["case"], kw["controller"]),
                horizon=horizon(kw["case"], kw["controller"]),
            ))  # fmt: skip
    shown = display or StudyDisplay(listing)
    q, cancel, manager = _manager_ignoring_sigint(workers)
    shown.listen(q)
    for group in (main_jobs, amp_jobs, stab_jobs):
        for kw in group:
            kw["progress"] = q
            kw["cancel"] = cancel
    phase_of = {kw["job"]: phase for phase, group in phases for kw in group}

    def on_done(o: RunOutcome, n: int, total: int) -> None:
        o.phase = phase_of.get(o.job, "main")
        shown.finished(o.job, o.line())

    try:
        t0 = time.perf_counter()
        shown.note(f"{len(listing)} runs: {len(main_jobs)} main, {len(amp_jobs)} PID "
                   f"amplitude study, {len(stab_jobs)} step study"
                   + (f" ({len(cells) - len(stab_jobs)} more taken from the main runs)"
                      if stability else ""))  # fmt: skip
        outcomes = run_many(main_jobs, workers, on_done, cancel.set)
        main_wall = time.perf_counter() - t0
        amp = run_many(amp_jobs, workers, on_done, cancel.set)
        stab = None
        if stability:
            done = {(o.setting, o.case, o.step): o for o in outcomes}
            new = iter(run_many(stab_jobs, workers, on_done, cancel.set))
            stab = [done.get(cell) or next(new) for cell in cells]
    finally:
        shown.close()
        if manager is not None:
            manager.shutdown()

    data = {}
    metrics: dict[tuple[int, str], TrackingMetrics | None] = {}
    for o in outcomes:
        key = (o.case, o.controller)
        if o.log_path is None or not Path(o.log_path).exists():
            metrics[key] = None
            continue
        d = load_run_data(Path(o.log_path), o.case, o.controller)
        data[key] = d
        ok = o.status == "ok"
        metrics[key] = tracking_metrics(d.t, d.q - d.qd, window) if ok else None

    machine = f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
    summary = report.write_all(
        out_dir=out_dir, outcomes=outcomes, data=data, metrics=metrics, window=window,
        amplitude_outcomes=amp, amplitudes=amplitudes, stability_outcomes=stab,
        log_dir=runs_dir, log_rate=_log_rate(),
        fmus=("the native (C) FMUs of `robocosim build --native`" if native
              else "the Python (pythonfmu) FMUs of `robocosim build`"),
        ct_reference=ct_refs, ct_note=ct_note,
    )  # fmt: skip
    timing = report.timing_md(outcomes, main_wall, workers, machine)
    (runs_dir / "timing.md").write_text(timing)
    if record_timing:
        (out_dir / "timing.md").write_text(timing)
    runs = [*outcomes, *amp, *(o for o in (stab or []) if o.job in phase_of
                               and phase_of[o.job] == "step study")]  # fmt: skip
    summary_file = dict(summary)
    (out_dir / "summary.json").write_text(json.dumps(summary_file, indent=2, sort_keys=True)
                                          + "\n")  # fmt: skip
    summary["counts"] = count_outcomes(runs, stab)
    summary["timing"] = str(runs_dir / "timing.md")
    return summary


def count_outcomes(runs: list[RunOutcome], stab: list[RunOutcome] | None) -> dict[str, dict]:
    """Per part of the study, how many runs ended how.

    In the step study a run that stops at an ``h`` above the largest bounded one counts as
    ``unbounded (as expected for larger h)``, a result, not a failure.
    """
    from runner.study.stability_report import step_notes

    notes = step_notes(stab or [])
    counts: dict[str, dict[str, int]] = {}
    for o in runs:
        if o.status == "ok":
            kind = "ok" if o.phase != "step study" else "bounded"
        elif o.phase == "step study" and notes.get(id(o), ("", False))[1]:
            kind = "unbounded (as expected for larger h)"
        else:
            kind = o.status
        part = counts.setdefault(o.phase, {})
        part[kind] = part.get(kind, 0) + 1
    return counts
