"""The text of ``robocosim info``: scenario, instances, channels, duration, counts, recovery."""

from __future__ import annotations

import json
import os
from collections import Counter

from runner.log.stream import EVENTS_TOPIC, open_log


def describe(path: str | os.PathLike[str]) -> str:
    """A human summary of a log (works on recovered logs; says what was recovered).

    Raises
    ------
    runner.log.stream.LogError
        Not an MCAP file, or nothing recoverable.
    """
    log = open_log(path)
    rec = log.recovery
    lines = [f"log:        {log.path} ({log.size} bytes)"]
    state = "finished" if rec.finished else \
        "data complete, summary damaged (recovered)" if rec.data_complete else \
        "unfinished (recovered)"
    lines.append(f"file:       {state} - {rec.summary()}")
    for note in rec.notes[:10]:
        lines.append(f"  - {note}")
    if len(rec.notes) > 10:
        lines.append(f"  - ... {len(rec.notes) - 10} more")
    sc = log.metadata.get("robocosim.scenario", {})
    if sc.get("path"):
        lines.append(f"scenario:   {sc['path']}")
    run = log.metadata.get("robocosim.run", {})
    if run:
        lines.append(f"step:       {run.get('step', '?')} s, decimation "
                     f"{run.get('decimation', '?')}, algorithm {run.get('algorithm', '?')}, order "
                     f"{', '.join(_json_list(run.get('order')))}")
        lines.append(f"planned:    {run.get('start', '?')} .. {run.get('stop', '?')} s")
    result = log.metadata.get("robocosim.result")
    rep = log.metadata.get("robocosim.replay")
    if rep:
        lines.append(f"replay of:  {rep.get('instance', '?')} with {rep.get('fmu', '?')}, "
                     f"{rep.get('steps', '?')} steps, tolerance {rep.get('tolerance', '?')}")
        try:
            devs = json.loads(rep.get("deviations", "[]"))
            worst = max(devs, key=lambda d: d["max_abs"]) if devs else None
        except (ValueError, KeyError, TypeError):
            worst = None
        if worst:
            lines.append(f"deviation:  largest {worst['max_abs']:.6g} {worst.get('unit', '')} "
                         f"({worst['output']})")
    elif result:
        err = f" ({result['error']})" if result.get("error") else ""
        lines.append(f"run:        {result.get('status', '?')}, {result.get('steps', '?')} steps "
                     f"to t = {result.get('t_end', '?')} s, wall {result.get('wall_time', '?')} s"
                     f", limit violations {result.get('limit_violations', '?')}{err}")
    else:
        lines.append("run:        no result record (the run did not finish writing its log)")
    if not rep:
        ended = ending(result or {}, log.events, run.get("stop"))
        if ended:
            lines.append(f"ended:      {ended}")
    data = log.data_channels()
    times = [(c.t_first, c.t_last) for c in data if c.t_first is not None]
    if times:
        t0 = min(a for a, _ in times)
        t1 = max(b for _, b in times if b is not None)
        lines.append(f"duration:   {t0 / 1e9:.9g} .. {t1 / 1e9:.9g} s ({(t1 - t0) / 1e9:.9g} s)")
    lines.append("instances:")
    for c in data:
        fmu = log.metadata.get(f"robocosim.fmu.{c.instance}", {})
        guid = fmu.get("guid", "?")
        lines.append(f"  {c.instance:<12} {c.model or fmu.get('model_name', '?'):<16} GUID {guid}"
                     f"  sha256 {fmu.get('sha256', '?')[:12]}")
    lines.append("channels:")
    for c in log.channels.values():
        span = "" if c.t_first is None else \
            f"  t = {c.t_first / 1e9:.9g} .. {(c.t_last or 0) / 1e9:.9g} s"
        what = "events" if c.topic == EVENTS_TOPIC else f"{len(c.columns)} signals"
        lines.append(f"  {c.topic:<14} {c.messages:>9} messages  {what}{span}")
    if log.events:
        kinds = Counter(str(e.get("kind", "?")) for e in log.events)
        lines.append("events:     " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))
        for e in log.events:
            if e.get("level") == "error":
                lines.append(f"  error at t = {e.get('time', '?')} s: {e.get('message', '')}")
    if log.attachments:
        lines.append("attachments: " + ", ".join(f"{a['name']} ({a['size']} bytes)"
                                                 for a in log.attachments))
    return "\n".join(lines)


def ending(result: dict[str, str], events: list[dict], stop: str | None) -> str | None:
    """How a run that an FMU ended early (FMI 2.0 section 4.2.3) ended; ``None`` otherwise.

    Parameters
    ----------
    result
        The log's ``robocosim.result`` record (empty when the log has none).
    events
        The log's ``/events`` messages: an unfinished log still has the ``terminated`` event.
    stop
        The planned stop time (s), as recorded in ``robocosim.run``.

    Returns
    -------
    str or None
        ``terminated by 't' at t = 0.4 s (fmi2Terminated, its last successful time 0.45 s),
        before the planned stop 1.0 s``.
    """
    who: str | None = result.get("terminated_by") or None
    at: object = result.get("t_end")
    last: object = result.get("last_successful_time") or None  # "": the FMU did not say
    if who is None:  # no result record (or an older one): the master's event says the same
        ev = next((e for e in events if e.get("kind") == "terminated"), None)
        if ev is None:
            return None
        who, at = str(ev.get("source", "?")), ev.get("time")
        data = ev.get("data") if isinstance(ev.get("data"), dict) else {}
        last = data.get("last_successful_time")
    text = f"terminated by {who!r} at t = {_seconds(at)} s (fmi2Terminated"
    text += f", its last successful time {_seconds(last)} s)" if last is not None else ")"
    if stop:
        text += f", before the planned stop {_seconds(stop)} s"
    return text


def _seconds(value: object) -> str:
    try:
        return f"{float(value):.9g}"  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return str(value)


def _json_list(text: str | None) -> list[str]:
    try:
        v = json.loads(text or "[]")
    except ValueError:
        return [str(text)]
    return [str(x) for x in v] if isinstance(v, list) else [str(v)]
