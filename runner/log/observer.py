"""The logging observer: the state rows of the logged steps, sent to the MCAP writer process."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from runner.log.header import JSON_MEDIA_TYPE, log_header, scenario_attachment
from runner.log.writer import LogClient
from runner.master.native.plan import NativePlan, Recorder
from runner.master.observers import ExecutionView, Observer
from runner.master.results import RunResult


class McapLogger(Observer):
    """Logs every ``decimation``-th step to MCAP through a writer process.

    Rows of the state vector are copied into a preallocated block; a block is sent when full
    and at every simulated second, followed by a flush request, so that a killed run keeps
    everything up to its last flush. Memory is bounded by the block size.

    Parameters
    ----------
    path
        Output file.
    decimation
        Log every N-th step (``t_0`` is always logged).
    in_process
        Write in this process (no writer process).
    flush_every
        Simulated seconds between flushes (at most 1).
    """

    def __init__(self, path: Path, decimation: int = 1, in_process: bool = False,
                 flush_every: float = 1.0, block_rows: int = 2048, compression: str = "zstd"
                 ) -> None:
        self.path = Path(path)
        self.dec = int(decimation)
        self.in_process = in_process
        self.flush_ns = int(min(flush_every, 1.0) * 1e9)
        self.block_rows = block_rows
        self.compression = compression
        self.client: Any = None
        self.logged = 0
        self.string_keys: list[str] = []

    def setup_failed(self, ex: ExecutionView) -> None:
        # the metadata, the events (the FMU's own messages) and, in finish, the result
        self._open(ex)
        self._drain()
        self.client.flush()

    def start(self, ex: ExecutionView) -> None:
        self._open(ex)
        self._drain()
        logged = ex.system.log.strings
        self.string_keys = [f"{n}.{v}" for n, vs in logged.items() for v in vs]
        self.strings: dict[str, str] = getattr(ex, "strings", {})
        self.last_strings: dict[str, str | None] = {k: None for k in self.string_keys}
        self._log_strings(ex.t0_ns)
        self._row(ex.t0_ns)
        self.client.flush()

    def _log_strings(self, t_ns: int) -> None:
        """String values that changed since the last logged step, as ``/events`` of kind
        ``string`` (``data``: ``signal``, ``value``); all of them at ``t_0``."""
        last = self.last_strings
        for key in self.string_keys:
            value = self.strings.get(key)
            if value is None or value == last[key]:
                continue
            last[key] = value
            inst, _, var = key.partition(".")
            self.client.event({"t_ns": t_ns, "time": t_ns / 1e9, "level": "info",
                               "kind": "string", "source": inst,
                               "message": f"{var} = {value!r}",
                               "data": {"signal": key, "value": value}})

    def _open(self, ex: ExecutionView) -> None:
        self.ex = ex
        self.state = ex.state
        per_second = max(1, int(1e9 // (ex.system.step_ns * self.dec)))
        self.cap = max(1, min(self.block_rows, per_second))
        n = len(ex.state)
        self.rows = np.zeros((self.cap, n))
        self.times = np.zeros(self.cap, dtype=np.int64)
        self.i = 0
        self.next_flush = ex.t0_ns + self.flush_ns
        self.last_wall_flush = time.monotonic()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        header = log_header(ex, self.path, self.compression)
        self.client = LogClient(header, in_process=self.in_process)
        attached = scenario_attachment(ex.system)
        if attached is not None:
            self.client.attachment(*attached)
        self.client.attachment("resolved_scenario.json", JSON_MEDIA_TYPE,
                               ex.resolved_json().encode())

    def _drain(self) -> None:
        evs = self.ex.pending_events
        while evs:
            self.client.event(evs.pop(0).as_dict())

    def _row(self, t_ns: int) -> None:
        i = self.i
        self.rows[i] = self.state
        self.times[i] = t_ns
        self.i = i + 1
        self.logged += 1
        if self.i == self.cap or t_ns >= self.next_flush:
            self._send(t_ns)

    def _send(self, t_ns: int) -> None:
        if self.i:
            self.client.block(self.times[: self.i], self.rows[: self.i])
            self.i = 0
        now = time.monotonic()
        if t_ns >= self.next_flush or now - self.last_wall_flush > 1.0:
            while self.next_flush <= t_ns:
                self.next_flush += self.flush_ns
            self.last_wall_flush = now
            self.client.flush()

    def native_plan(self, ex: ExecutionView) -> NativePlan:
        # the loop fills self.rows/self.times itself and returns when the block is full or a
        # row reaches the next flush time: the same rows and sends as step()
        self.rec = Recorder(every=self.dec, rows=self.rows, times=self.times)
        self.native_resume()
        return NativePlan(recorders=[self.rec])

    def native_resume(self) -> None:
        self.rec.count = self.i
        self.rec.stop_ns = self.next_flush

    def native_sync(self, k: int, t_ns: int) -> None:
        if self.ex.pending_events:
            self._drain()
        added = self.rec.count - self.i
        if not added:
            return
        self.i = self.rec.count
        self.logged += added
        last = int(self.times[self.i - 1])
        if self.i == self.cap or last >= self.next_flush:
            self._send(last)

    def step(self, k: int, t_ns: int) -> None:
        if self.ex.pending_events:
            self._drain()
        if k % self.dec:
            return
        if self.string_keys:
            self._log_strings(t_ns)
        i = self.i
        self.rows[i] = self.state
        self.times[i] = t_ns
        i += 1
        self.i = i
        self.logged += 1
        if i == self.cap or t_ns >= self.next_flush:
            self._send(t_ns)

    def finish(self, ex: ExecutionView, result: RunResult) -> None:
        if self.client is None:
            return
        try:
            self._drain()
            if self.i:
                self.client.block(self.times[: self.i], self.rows[: self.i])
                self.i = 0
            self.client.metadata("robocosim.result", result.as_metadata())
            self.client.close()
        except Exception:
            self.client.abort()
            raise
        finally:
            self.client = None
