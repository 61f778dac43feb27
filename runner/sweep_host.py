"""A child process that runs sweep cases for a Dask worker, replaced every N cases.

Loading FMUs in a long-lived process leaks: every instantiation extracts and ``dlopen``s the
FMU's binaries again, and libraries that started an embedded interpreter are never unloaded
(fmpy users report crashes after about a thousand simulations in one process). A Dask worker
therefore does not run cases itself: it hands each case to a :class:`CaseHost`, a plain child
process (``python -m runner.sweep_host``) that is replaced after ``recycle_after`` cases. The
child also isolates the worker from hard crashes of an FMU (a segfault fails one case, not the
worker). ``subprocess`` is used rather than ``multiprocessing`` because Dask worker processes
are daemonic and may not have ``multiprocessing`` children.

Protocol: length-prefixed pickles. The parent writes ``(case, runner)`` to the child's stdin;
the child answers on a private copy of its original stdout (its fd 1 is redirected to stderr,
so that FMU or library prints cannot corrupt the protocol). The child exits on end of input,
and within a second of its worker's death, so it never outlives its worker.
"""

from __future__ import annotations

import atexit
import importlib
import os
import pickle
import signal
import struct
import subprocess
import sys
import threading
import time
from typing import IO, Any

_HEADER = struct.Struct("<Q")


def _write_frame(stream: IO[bytes], obj: Any) -> None:
    import cloudpickle  # shipped with dask; pickles test-local runner functions by value

    data = cloudpickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def _read_exact(stream: IO[bytes], n: int) -> bytes | None:
    chunks = []
    while n:
        b = stream.read(n)
        if not b:
            return None
        chunks.append(b)
        n -= len(b)
    return b"".join(chunks)


def _read_frame(stream: IO[bytes]) -> Any:
    head = _read_exact(stream, _HEADER.size)
    if head is None:
        raise EOFError
    body = _read_exact(stream, _HEADER.unpack(head)[0])
    if body is None:
        raise EOFError
    return pickle.loads(body)


class CaseHost:
    """Runs cases in a child process, starting a fresh one every ``recycle_after`` cases.

    Parameters
    ----------
    recycle_after
        Cases per child process (>= 1).
    """

    def __init__(self, recycle_after: int) -> None:
        if recycle_after < 1:
            raise ValueError("recycle_after must be >= 1")
        self.recycle_after = recycle_after
        self.proc: subprocess.Popen[bytes] | None = None
        self.done_in_proc = 0
        self.started = 0
        self._lock = threading.Lock()

    def _start(self) -> subprocess.Popen[bytes]:
        self.stop()
        env = dict(os.environ)
        # The child must import this package the way the worker did.
        paths = [p for p in sys.path if p]
        env["PYTHONPATH"] = os.pathsep.join(paths)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "runner.sweep_host"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
        )
        self.done_in_proc = 0
        self.started += 1
        return self.proc

    def stop(self) -> None:
        """End the child process (closing its input; killed if it does not exit in 5 s)."""
        proc, self.proc = self.proc, None
        if proc is None:
            return
        try:
            if proc.stdin:
                proc.stdin.close()
            proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            proc.kill()
            proc.wait()
        finally:
            if proc.stdout:
                proc.stdout.close()

    def ensure_started(self) -> int | None:
        """Start the child now if there is none (its start then overlaps the dispatch)."""
        with self._lock:
            if self.proc is None or self.proc.poll() is not None:
                self._start()
            return self.proc.pid if self.proc is not None else None

    def run(self, case: Any, runner: Any) -> dict[str, Any]:
        """Run one case in the child: ``runner(case)`` there, its record returned here.

        A child that dies during the case (a crash in an FMU) makes a ``failed`` record naming
        its exit status; the next case starts a new child.
        """
        with self._lock:
            proc = self.proc
            if proc is None or proc.poll() is not None or self.done_in_proc >= self.recycle_after:
                proc = self._start()
            assert proc.stdin is not None and proc.stdout is not None
            try:
                _write_frame(proc.stdin, (case, runner))
                kind, payload = _read_frame(proc.stdout)
            except (EOFError, BrokenPipeError, OSError):
                code = proc.wait()
                self.proc = None
                why = f"signal {-code}" if code < 0 else f"exit status {code}"
                return {
                    "status": "failed",
                    "error": f"the case process died ({why}) while running the case",
                }
            self.done_in_proc += 1
            if kind == "error":  # the runner itself raised (it should return a record)
                return {"status": "failed", "error": str(payload)}
            return payload


_HOSTS: dict[int, CaseHost] = {}
_HOSTS_LOCK = threading.Lock()


def host_for(recycle_after: int) -> CaseHost:
    """The process-wide :class:`CaseHost` of this worker for ``recycle_after``."""
    with _HOSTS_LOCK:
        host = _HOSTS.get(recycle_after)
        if host is None:
            host = _HOSTS[recycle_after] = CaseHost(recycle_after)
        return host


def prestart(recycle_after: int) -> int | None:
    """Start this worker's case child ahead of its first case (``Client.run`` at dispatch):
    the ~0.3 s a fresh Python process takes to start and import the master then no longer
    delays the worker's first case. Returns the child's pid (None with ``recycle_after = 0``).
    """
    if recycle_after < 1:
        return None
    return host_for(recycle_after).ensure_started()


async def prestart_on_worker(recycle_after: int) -> int | None:
    """:func:`prestart` as the coroutine ``Client.run(..., wait=False)`` needs (it runs in the
    worker's event loop; starting the child takes a few milliseconds)."""
    return prestart(recycle_after)


@atexit.register
def _stop_hosts() -> None:
    for host in list(_HOSTS.values()):
        host.stop()


def _exit_with_parent(interval: float = 1.0) -> None:
    """End this child within ``interval`` s of its worker's death (even mid-case)."""
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(interval)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="robocosim-parent-watch", daemon=True).start()


def _child_main() -> int:
    """The child's loop: read ``(case, runner)``, run, answer, until end of input."""
    # Ctrl-C in a terminal reaches the whole process group: the sweep's client decides what
    # an interruption means; this child just ends with its worker (end of input).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    proto = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # prints (ours, an FMU's) go to stderr, never into the protocol
    sys.stdout = sys.stderr
    stdin = sys.stdin.buffer
    _exit_with_parent()
    from runner.sweep import resolve_runner

    # what every co-simulation case needs, imported while the first case is being dispatched
    for module in ("fmpy.fmi2", "runner.api"):
        importlib.import_module(module)

    while True:
        try:
            case, runner = _read_frame(stdin)
        except EOFError:
            return 0
        try:
            fn = resolve_runner(runner)
            _write_frame(proto, ("ok", fn(case)))
        except BaseException as exc:  # report, keep serving
            _write_frame(proto, ("error", f"{type(exc).__name__}: {exc}"))
            if isinstance(exc, KeyboardInterrupt | SystemExit):
                return 1


if __name__ == "__main__":
    sys.exit(_child_main())
