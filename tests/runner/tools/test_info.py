"""``robocosim info`` on logs of runs that an FMU ended early (FMI 2.0 section 4.2.3).

``RcsCTerminate`` (``fmu_sources/c``) outputs y = t and, asked to step past its ``stop_at``,
returns fmi2Discard with fmi2Terminated true and fmi2LastSuccessfulTime = ``stop_at``; with
stop_at = 0.45 s and h = 0.1 s every instance completed t = 0.4 s.
"""

from __future__ import annotations

from pathlib import Path

from runner.master.results import Event
from runner.tools.info import describe, ending

from ..conftest import cli


def test_info_says_who_terminated_the_run_and_when(c_fmus: dict[str, Path],
                                                   tmp_path: Path) -> None:
    scen = tmp_path / "t.toml"
    scen.write_text(f'[simulation]\nstop = 1.0\nstep = 0.1\n[instances.t]\n'
                    f'fmu = "{c_fmus["RcsCTerminate"]}"\n'
                    f'[instances.t.parameters]\nstop_at = 0.45\n')
    log = tmp_path / "t.mcap"
    assert cli("run", str(scen), "-o", str(log)).returncode == 0
    p = cli("info", str(log))
    assert p.returncode == 0, p.stderr
    assert ("ended:      terminated by 't' at t = 0.4 s (fmi2Terminated, its last successful "
            "time 0.45 s), before the planned stop 1 s") in p.stdout.splitlines()
    assert "run:        terminated, 4 steps to t = 0.4 s" in p.stdout


def test_a_run_that_reached_its_stop_time_has_no_ending_line(c_fmus: dict[str, Path],
                                                              tmp_path: Path) -> None:
    scen = tmp_path / "t.toml"
    scen.write_text(f'[simulation]\nstop = 0.3\nstep = 0.1\n[instances.t]\n'
                    f'fmu = "{c_fmus["RcsCTerminate"]}"\n')  # stop_at defaults past 0.3 s
    log = tmp_path / "t.mcap"
    assert cli("run", str(scen), "-o", str(log)).returncode == 0
    text = describe(log)
    assert "run:        ok" in text and "ended:" not in text


def test_without_a_result_record_the_terminated_event_tells() -> None:
    """A log cut before its result record still has the master's ``terminated`` event."""
    ev = Event(400_000_000, "info", "terminated", "t", "instance 't' terminated the simulation",
               data={"last_successful_time": 0.45}).as_dict()
    assert ending({}, [ev], "1.0") == ("terminated by 't' at t = 0.4 s (fmi2Terminated, its "
                                       "last successful time 0.45 s), before the planned stop "
                                       "1 s")
    ev = Event(400_000_000, "info", "terminated", "t", "...", data={}).as_dict()
    assert ending({}, [ev], None) == "terminated by 't' at t = 0.4 s (fmi2Terminated)"
    assert ending({"status": "ok", "terminated_by": ""}, [], "1.0") is None
