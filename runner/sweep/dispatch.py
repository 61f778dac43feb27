"""Parameter sweeps and Monte Carlo studies on Dask distributed.

A sweep (:mod:`runner.sweep.config`) expands into cases; :func:`run_sweep` sends every case
that has no result yet to a Dask cluster (an existing scheduler, or a :class:`LocalCluster` of
processes with one thread each, started and stopped here), collects each case's record as it
completes, and writes ``OUT/results.csv`` and ``OUT/results.parquet`` (one row per case).

On a worker, a case is a full co-simulation through the FMUs (:func:`run_case`, using
:func:`runner.api.run`): it writes its MCAP log to ``OUT/logs/<case_id>.mcap`` and returns
the Table 3 metrics of ``e = plant.q - source.qd`` over the sweep's window, computed online at
every communication step (the log may be decimated). Cases run in a child process of the
worker that is replaced every ``recycle_after`` cases (:mod:`runner.sweep.host`).

Output folder::

    OUT/sweep.toml          copy of the sweep file
    OUT/fmus/*.fmu          the FMUs every case uses (copied once; kept on resume)
    OUT/ssp/<name>-<hash>/  each .ssp base scenario, unpacked once; its cases load its SSD
    OUT/cases.json          the expanded cases (id, scenario, overrides)
    OUT/cases/<id>.json     one record per finished case: the resume state
    OUT/logs/<id>.mcap      one log per case
    OUT/results.csv, OUT/results.parquet

Resume: a case whose record exists in ``OUT/cases`` is not run again (``retry_failed``
re-runs the failed ones; a case an FMU terminated is a result, as deterministic as an ok
one). Case ids carry a hash of the case's base scenario (path and text), overrides, horizon,
step and window, so editing the sweep file or a scenario re-runs exactly the cases that
changed. The FMUs are not part of the hash: after rebuilding them, use a new
output folder.
"""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import socket
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from runner.errors import InputError
from runner.sweep.bases import unpack_ssp
from runner.sweep.case import DEFAULT_RUNNER, METRIC_COLUMNS, RunnerRef, resolve_runner
from runner.sweep.config import CaseSpec, SweepSpec

#: Case statuses that are results, not failures: the run reached its stop time, or an FMU
#: ended it early (FMI 2.0 section 4.2.3; ``robocosim run`` exits 0 then too).
DONE_STATUSES = ("ok", "terminated")

LEAD_COLUMNS = [
    "case_id", "index", "scenario", "sample", "grid_point", "status", "error", "wall_s",
]  # fmt: skip


# --------------------------------------------------------------------------------------------
# one case, on a worker
# --------------------------------------------------------------------------------------------
def _rss_mb(pid: int | None = None) -> float | None:
    try:
        import psutil

        return psutil.Process(pid).memory_info().rss / 2**20
    except Exception:
        return None


def execute_case(case: CaseSpec, runner: RunnerRef, recycle_after: int) -> dict[str, Any]:
    """What a Dask task runs: one case, timed, in this process or in a recycled child.

    Parameters
    ----------
    case
        The case.
    runner
        The case runner (``"module:function"`` or a callable returning a record).
    recycle_after
        ``0``: run the case in this process; ``N >= 1``: in a child process replaced after
        ``N`` cases (:class:`runner.sweep.host.CaseHost`).

    Returns
    -------
    dict
        The runner's record plus ``wall_s``, ``host``, ``pid`` (the process that ran the case)
        and ``rss_mb`` (its resident memory after the case, MiB).
    """
    t0 = time.perf_counter()
    if recycle_after:
        from runner.sweep.host import lease_host

        with lease_host(recycle_after) as host:
            rec = host.run(case, runner)
            pid = host.proc.pid if host.proc is not None else None
    else:
        try:
            rec = resolve_runner(runner)(case)
        except Exception as exc:
            rec = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
        pid = os.getpid()
    rec = dict(rec)
    rec.setdefault("status", "failed")
    rec["wall_s"] = time.perf_counter() - t0
    rec["host"] = socket.gethostname()
    rec["pid"] = pid
    rec["rss_mb"] = _rss_mb(pid) if pid is not None else None
    return rec


# --------------------------------------------------------------------------------------------
# checks in the client, before dispatch
# --------------------------------------------------------------------------------------------
def fmu_folder(spec: SweepSpec) -> Path:
    """The folder where the sweep's bare FMU names are found (and built before dispatch).

    ``[sweep] fmu_dir``, else ``$ROBOCOSIM_FMU_DIR``, else the first TOML scenario's rule
    (``[simulation] fmu_dir``, default ``../build/fmus`` next to the scenario). A sweep of SSP
    systems only needs none (:func:`runner.sweep.bases.uses_fmu_folder`): their FMUs are theirs.
    """
    from runner.system.scenario import DEFAULT_FMU_DIR, FMU_DIR_ENV, is_ssp, load_scenario

    if spec.fmu_dir is not None:
        return spec.fmu_dir
    if os.environ.get(FMU_DIR_ENV):
        return Path(os.environ[FMU_DIR_ENV]).resolve()
    first = next((s for s in spec.scenarios if not is_ssp(s)), spec.scenarios[0])
    sc = load_scenario(first)
    sim = sc.data.get("simulation", {})
    rel = sim.get("fmu_dir", DEFAULT_FMU_DIR) if isinstance(sim, dict) else DEFAULT_FMU_DIR
    return (first.parent / str(rel)).resolve()


def snapshot_fmus(fmu_dir: Path, out: Path) -> Path:
    """Copy the FMUs into ``out/fmus`` once; every case of the sweep then uses that copy.

    A rebuild of ``fmu_dir`` while the sweep runs (or between a run and its resume) cannot mix
    FMU versions inside one sweep. To use rebuilt FMUs, start a new output folder (or delete
    ``out/fmus``).
    """
    dest = Path(out) / "fmus"
    if dest.is_dir() and any(dest.glob("*.fmu")):
        return dest.resolve()
    src = sorted(Path(fmu_dir).glob("*.fmu"))
    if not src:
        raise InputError(
            f"no FMU in {fmu_dir}; build them into that folder with "
            f"`robocosim build --out {fmu_dir}`"
        )
    tmp = Path(out) / "fmus.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for f in src:
        shutil.copy2(f, tmp / f.name)
    os.replace(tmp, dest)
    return dest.resolve()


def check_sweep(spec: SweepSpec, fmu_dir: Path | None) -> dict[tuple[str, str], Any]:
    """Check every base scenario with the sweep's overrides against the FMUs.

    Returns the nominal value of every ``relative`` parameter without an explicit
    ``nominal`` (from the scenario, else the FMU's start value), per scenario.

    Raises
    ------
    InputError
        With the sweep file's line of each offending parameter.
    """
    from runner.system.scenario import load_scenario

    problems: list[str] = []
    nominals: dict[tuple[str, str], Any] = {}
    line_of = {p.name: p.line for p in spec.parameters}
    for k in spec.fixed:
        line_of[k] = spec.line_of(f"set.{k}")
    for scen in spec.scenarios:
        sc = load_scenario(scen)
        if fmu_dir is not None:
            sc.fmu_dir = fmu_dir
        if spec.stop is not None:
            sc.stop = spec.stop
        if spec.step is not None:
            sc.step = spec.step
        sc.log_file = None
        probe: dict[str, Any] = dict(spec.fixed)
        for p in spec.parameters:
            if p.name in ("simulation.step", "simulation.stop"):
                setattr(sc, p.name.split(".")[1], p.values[0])
            elif p.kind == "grid":
                probe[p.name] = p.values[0]
        for k, v in probe.items():
            try:
                sc.set(k, v)
            except InputError as exc:
                where = f"{spec.path}:{line_of.get(k, 0)}" if line_of.get(k) else str(spec.path)
                problems.extend(f"{where}: {k}: {m}" for m in exc.problems)
        try:
            system = sc.resolve()
        except InputError as exc:
            for m in exc.problems:
                hit = next((k for k in probe if _mentions(m, k)), None)
                if hit is not None and line_of.get(hit):
                    problems.append(f"{spec.path}:{line_of[hit]}: {hit}: {m}")
                else:
                    problems.append(f"{spec.path}: with scenario {scen.name}: {m}")
            continue
        for p in spec.random_parameters:
            inst, _, var = p.name.partition(".")
            where = f"{spec.path}:{p.line}" if p.line else str(spec.path)
            ispec = system.instances.get(inst)
            vs = ispec.fmu.lookup(var) if ispec is not None else None
            if vs is None:
                problems.append(
                    f"{where}: {p.name}: unknown instance or parameter in scenario {scen.name}"
                )
                continue
            if any(not v.settable or v.type != "Real" for v in vs):
                problems.append(
                    f"{where}: {p.name}: a random parameter must be a Real parameter or input"
                )
                continue
            if p.relative is not None and p.nominal is None:
                vals = [ispec.start_values.get(v.name, v.start) for v in vs]
                if any(x is None for x in vals):
                    problems.append(
                        f"{where}: {p.name}: no start value to vary around; give nominal = ..."
                    )
                    continue
                nominals[(str(scen), p.name)] = (
                    [float(x) for x in vals] if len(vs) > 1 else float(vals[0])
                )
    if problems:
        raise InputError(problems)
    return nominals


def _mentions(message: str, key: str) -> bool:
    inst, _, var = key.partition(".")
    return f"instances.{inst}.parameters.{var}" in message or f"instance {inst!r}" in message


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------
def _flatten(prefix: str, value: Any) -> Iterator[tuple[str, Any]]:
    if isinstance(value, list | tuple):
        for i, v in enumerate(value, start=1):
            yield f"{prefix}[{i}]", v
    else:
        yield prefix, value


class ResultStore:
    """Per-case records in ``OUT/cases/<id>.json`` and the collected tables."""

    def __init__(self, out_dir: Path) -> None:
        self.out = Path(out_dir)
        self.cases_dir = self.out / "cases"
        self.cases_dir.mkdir(parents=True, exist_ok=True)

    def load(self) -> dict[str, dict[str, Any]]:
        """Every record present, by case id (unreadable files are ignored: re-run)."""
        out: dict[str, dict[str, Any]] = {}
        for p in sorted(self.cases_dir.glob("*.json")):
            try:
                rec = json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                continue
            if isinstance(rec, dict) and rec.get("case_id") == p.stem:
                out[p.stem] = rec
        return out

    def save(self, rec: dict[str, Any]) -> None:
        """Write one record atomically (a killed sweep never leaves a half record)."""
        path = self.cases_dir / f"{rec['case_id']}.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(rec, indent=1, default=str), encoding="utf-8")
        os.replace(tmp, path)

    def write_tables(self, cases: list[CaseSpec], records: dict[str, dict[str, Any]]) -> Path:
        """Write ``results.csv`` and ``results.parquet`` (one row per case with a record)."""
        rows = [records[c.case_id] for c in cases if c.case_id in records]
        columns = _columns(rows)
        csv_path = self.out / "results.csv"
        tmp = csv_path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in columns})
        os.replace(tmp, csv_path)
        self._write_parquet(rows, columns)
        return csv_path

    def _write_parquet(self, rows: list[dict[str, Any]], columns: list[str]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        data: dict[str, list[Any]] = {c: [r.get(c) for r in rows] for c in columns}
        arrays = {}
        for c, vals in data.items():
            present = [v for v in vals if v is not None]
            if present and all(isinstance(v, bool) for v in present):
                arrays[c] = pa.array(vals, type=pa.bool_())
            elif present and all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in present
            ):
                arrays[c] = pa.array(
                    [None if v is None else float(v) for v in vals]
                    if any(isinstance(v, float) for v in present)
                    else vals
                )
            else:
                arrays[c] = pa.array(
                    [None if v is None else str(v) for v in vals], type=pa.string()
                )
        path = self.out / "results.parquet"
        tmp = path.with_suffix(".parquet.tmp")
        pq.write_table(pa.table(arrays), tmp)
        os.replace(tmp, path)


def _columns(rows: list[dict[str, Any]]) -> list[str]:
    seen = list(LEAD_COLUMNS)
    params: list[str] = []
    metrics = [c for c in METRIC_COLUMNS]
    rest: list[str] = []
    for r in rows:
        for k in r:
            if k in seen or k in params or k in metrics or k in rest:
                continue
            (params if k.startswith("param:") else rest).append(k)
    return seen + params + metrics + rest


def case_record(case: CaseSpec, rec: dict[str, Any]) -> dict[str, Any]:
    """The results row of a case: identity, parameters (``param:NAME[i]``), then the record."""
    row: dict[str, Any] = {
        "case_id": case.case_id,
        "index": case.index,
        "scenario": Path(case.scenario).stem,
        "sample": case.sample,
        "grid_point": case.grid_point,
    }
    for name, value in case.parameters.items():
        if name == "scenario":
            continue
        for k, v in _flatten(name, value):
            row[f"param:{k}"] = v
    row["stop"] = case.stop
    row["step"] = case.step
    if case.window is not None:
        row["window_start"], row["window_end"] = case.window
    row.update(rec)
    row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    return row


# --------------------------------------------------------------------------------------------
# the sweep
# --------------------------------------------------------------------------------------------
@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out_dir, results_csv, results_parquet
        Where the results are.
    total, skipped, ran, ok, terminated, failed
        Case counts: in the sweep, already done before this run (resume), run now, and the
        status counts over every case with a record (``terminated``: an FMU ended the run
        before its stop time; neither ok nor failed).
    wall_s
        Wall time of this run (s).
    records
        Every case's row, by case id.
    """

    out_dir: Path
    results_csv: Path
    results_parquet: Path
    total: int
    skipped: int
    ran: int
    ok: int
    failed: int
    wall_s: float
    records: dict[str, dict[str, Any]] = field(default_factory=dict)
    interrupted: bool = False
    terminated: int = 0

    @property
    def saved(self) -> int:
        """Cases with a record."""
        return self.ok + self.terminated + self.failed

    def summary(self) -> str:
        """One line for the command (``N terminated`` only when some case was)."""
        terminated = f"{self.terminated} terminated, " if self.terminated else ""
        return (
            f"{self.total} cases: {self.ok} ok, {terminated}{self.failed} failed "
            f"({self.ran} run now, {self.skipped} already done) in {self.wall_s:.1f} s; "
            f"results {self.results_csv}"
        )


#: Dask settings of the LocalCluster a sweep starts. Its tasks are whole co-simulations that
#: run for seconds to minutes in a child process while the worker waits: the worker's 10 ms
#: stack profiler, the 20 ms event-loop tick monitor and the frequent system and memory monitors
#: only take CPU from the cases (measured idle: 4 % of a core per worker and 4.5 % for the
#: scheduler, 0.5 % and 1.2 % with these settings).
LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "2s",
}


@contextlib.contextmanager
def dask_client(
    scheduler: str | None, workers: int | None, *, case_children: bool = True
) -> Iterator[Any]:
    """A Dask client on ``scheduler``, or on a LocalCluster started (and stopped) here.

    The LocalCluster has ``workers`` worker processes (default: the CPU count), one thread
    each, a dashboard on a free port, no memory-based pausing (a case's memory is its child's)
    and the quiet monitoring of :data:`LOCAL_CLUSTER_CONFIG`. With ``case_children`` each
    worker starts its case child process as it starts (:mod:`runner.sweep.worker`); without,
    at the first case that needs one. An existing scheduler keeps its own configuration.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        client = Client(scheduler, timeout="30s")
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        cluster = LocalCluster(
            n_workers=n,
            processes=True,
            threads_per_worker=1,
            dashboard_address=":0",  # a free port: several sweeps may run on one machine
            memory_limit=0,
            silence_logs=40,
            preload=["runner.sweep.worker"] if case_children else [],
        )
        client = Client(cluster)
        try:
            yield client
        finally:
            with contextlib.suppress(Exception):  # a worker that is gone has nothing to say
                client.run(_quiet_shutdown)
            client.close()
            cluster.close()


def _quiet_shutdown() -> None:
    """Silence a closing worker's Dask loggers: a heartbeat that races the close logs a
    "Failed to communicate with scheduler" traceback (dask/distributed#7105) after every case
    has finished well; errors before the close stay visible."""
    import logging

    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    client: Any = None,
    runner: RunnerRef = DEFAULT_RUNNER,
    fmu_dir: Path | None = None,
    check: bool = True,
    retry_failed: bool = False,
    progress: bool | None = None,
    recycle_after: int | None = None,
    on_result: Callable[[dict[str, Any]], None] | None = None,
    announce: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run every case of a sweep that has no result yet, on Dask, and collect the results.

    Parameters
    ----------
    spec
        The sweep (:func:`runner.sweep.config.load_sweep`).
    out_dir
        Output folder (see the module docstring for its contents).
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``); ``None``: a LocalCluster
        of ``workers`` processes with one thread each, for this call only.
    workers
        Worker processes of the LocalCluster (default: the CPU count).
    client
        An existing :class:`distributed.Client` to use instead (neither started nor closed).
    runner
        The case runner, ``"module:function"`` or a callable (tests inject fakes here).
    fmu_dir
        FMU folder; its FMUs are copied once into ``out_dir/fmus`` (kept on resume) and every
        case uses that copy (the output folder must be visible to every worker).
    check
        Check the scenarios and overrides against the FMUs first (:func:`check_sweep`).
    retry_failed
        Also re-run the cases recorded as failed.
    progress
        Show a tqdm progress bar (``None``: only on a terminal).
    recycle_after
        Cases per worker child process; default: the sweep's ``recycle_after``.
    on_result
        Called with every new record, in completion order (after it is saved).
    announce
        Called once the cluster is up, with a line that names the cases to run, the cluster
        (workers, threads) and its Dask dashboard.

    Returns
    -------
    SweepOutcome
        ``interrupted`` is set if Ctrl-C stopped it (finished cases are saved; re-run resumes).
    """
    t0 = time.perf_counter()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    if fmu_dir is not None:
        fmu_dir = snapshot_fmus(Path(fmu_dir), out)
        spec.fmu_dir = fmu_dir
    nominals = check_sweep(spec, fmu_dir) if check else {}
    cases = spec.cases(out, nominals)
    for archive, ssd in sorted({(c.scenario, c.load_from) for c in cases if c.load_from}):
        unpack_ssp(Path(archive), Path(ssd))  # before dispatch: every case loads this copy
    store = ResultStore(out)
    (out / "sweep.toml").write_text(spec.text, encoding="utf-8")
    (out / "cases.json").write_text(
        json.dumps([asdict(c) for c in cases], indent=1, default=str), encoding="utf-8"
    )
    existing = store.load()
    wanted = {c.case_id for c in cases}
    records = {k: v for k, v in existing.items() if k in wanted}
    todo = [
        c
        for c in cases
        if c.case_id not in records
        or (retry_failed and records[c.case_id].get("status") not in DONE_STATUSES)
    ]
    # Sample-major order: an interrupted study has as many samples of every grid point.
    todo.sort(key=lambda c: (c.sample or 0, c.index))
    skipped = len(cases) - len(todo)
    recycle = spec.recycle_after if recycle_after is None else recycle_after
    ran = 0
    interrupted = False
    if todo:
        bar = _progress_bar(len(cases), skipped, progress)
        ctx = (
            contextlib.nullcontext(client)
            if client is not None
            else dask_client(scheduler, workers, case_children=recycle > 0)
        )
        try:
            with ctx as cl:
                if announce is not None:
                    line = _cluster_line(cl, len(todo), skipped, scheduler, own=client is None)
                    if bar is not None:
                        bar.clear()
                    announce(line)
                    if bar is not None:
                        bar.refresh()
                ran = _dispatch(cl, cases, todo, runner, recycle, store, records, bar, on_result)
        except KeyboardInterrupt:
            interrupted = True
            ran = sum(1 for c in todo if c.case_id in records and c.case_id not in existing)
        finally:
            if bar is not None:
                bar.close()
    csv_path = store.write_tables(cases, records)
    statuses = [records[c.case_id].get("status") for c in cases if c.case_id in records]
    outcome = SweepOutcome(
        out_dir=out,
        results_csv=csv_path,
        results_parquet=out / "results.parquet",
        total=len(cases),
        skipped=skipped,
        ran=ran,
        ok=statuses.count("ok"),
        terminated=statuses.count("terminated"),
        failed=sum(1 for s in statuses if s not in DONE_STATUSES),
        wall_s=time.perf_counter() - t0,
        records=records,
        interrupted=interrupted,
    )
    if interrupted:
        raise SweepInterrupted(outcome)
    return outcome


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C during a sweep; ``outcome`` holds what was saved (re-run to resume)."""

    def __init__(self, outcome: SweepOutcome) -> None:
        super().__init__("sweep interrupted")
        self.outcome = outcome


def _cluster_line(client: Any, todo: int, done: int, scheduler: str | None, own: bool) -> str:
    """``8 cases to run (2 already done) on a LocalCluster of 2 worker(s), 2 thread(s); ...``."""
    try:
        workers = client.scheduler_info()["workers"].values()
        size = f"{len(workers)} worker(s), {sum(w.get('nthreads', 0) for w in workers)} thread(s)"
    except Exception:  # an old scheduler: the line only informs
        size = "unknown size"
    if scheduler:
        where = f"the cluster at {scheduler}"
    else:
        where = "a LocalCluster" if own else "the given cluster"
    try:
        dashboard = f"; Dask dashboard {client.dashboard_link}"
    except Exception:  # no dashboard (bokeh missing or disabled)
        dashboard = ""
    return f"{todo} cases to run ({done} already done) on {where} of {size}{dashboard}"


def _progress_bar(total: int, done: int, progress: bool | None) -> Any:
    if progress is None:
        progress = sys.stderr.isatty()
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="case", desc="sweep", dynamic_ncols=True)


def _dispatch(
    client: Any,
    cases: list[CaseSpec],
    todo: list[CaseSpec],
    runner: RunnerRef,
    recycle: int,
    store: ResultStore,
    records: dict[str, dict[str, Any]],
    bar: Any,
    on_result: Callable[[dict[str, Any]], None] | None,
) -> int:
    """Submit the cases, save each record as it completes; returns how many completed."""
    from distributed import as_completed

    if recycle:
        from runner.sweep.host import prestart_on_worker

        try:  # every worker without one starts its case children now, during the submission
            client.run(prestart_on_worker, wait=False)
        except Exception:  # an old scheduler or a worker that left: the first case starts it
            pass
    futures = {}
    token = uuid.uuid4().hex[:8]  # a cancelled task of an earlier run may still hold its key
    for c in todo:
        fut = client.submit(
            execute_case, c, runner, recycle, key=f"robocosim-{c.case_id}-{token}", retries=0
        )
        futures[fut] = c
    done = 0
    last_tables = time.monotonic()
    ac = as_completed(list(futures))
    try:
        for fut in ac:
            case = futures.pop(fut)
            try:
                rec = fut.result()
            except Exception as exc:  # the task itself failed (worker killed, ...)
                rec = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"}
            fut.release()
            if rec.get("status") == "interrupted":  # Ctrl-C reached the case: not a result
                continue
            row = case_record(case, rec)
            store.save(row)
            records[case.case_id] = row
            done += 1
            if bar is not None:
                bar.update(1)
                if row.get("status") not in DONE_STATUSES:
                    bar.write(f"{case.case_id}: failed: {row.get('error')}")
            if on_result is not None:
                on_result(row)
            if time.monotonic() - last_tables > 30:
                store.write_tables(cases, records)
                last_tables = time.monotonic()
    except BaseException:
        client.cancel(list(futures), force=True)
        raise
    return done
