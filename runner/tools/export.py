"""Export log signals to CSV or Parquet, streaming (memory bounded whatever the log length).

Layout (fmpy's CSV results): a ``time`` column in seconds, then one column per scalar signal
named ``instance.variable``, vector elements as ``instance.q[1]``, ``instance.q[2]``, ...
CSV values are written in their shortest round-tripping form (Arrow's CSV writer, like Python's
``repr``), so reading them back gives exactly the logged float64 values; ``nan``, ``inf`` and
``-inf`` stand for non-finite values. Columns keep their FMI types: Integer and Enumeration
as integers, Boolean as ``true``/``false`` (Parquet int64 and bool), String as text (the value
logged last at or before each row's time; in CSV in double quotes, as every text value then).
A CSV table may go to standard output (``out="-"``); a Parquet file may not: its metadata is
written last, in a footer that readers seek to, so it needs a file.
"""

from __future__ import annotations

import contextlib
import difflib
import fnmatch
import json
import os
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from runner.errors import InputError
from runner.files import check_output, is_stdout, refuse_stdout, replace_file
from runner.log.stream import Column, LogStream, open_log
from runner.timebase import parse_window

FORMATS = ("csv", "parquet")


def string_signals(log: LogStream) -> list[str]:
    """The String signals a log holds (``instance.variable``; values on ``/events``)."""
    try:
        names = json.loads(log.metadata.get("robocosim.run", {}).get("strings", "[]") or "[]")
    except ValueError:
        return []
    return [str(n) for n in names] if isinstance(names, list) else []


def _matches(pat: str, name: str) -> bool:
    glob = pat.replace("[", "[[]") if any(ch in pat for ch in "*?") else None
    base = name.split("[", 1)[0]
    return pat in (name, base) or (glob is not None and fnmatch.fnmatchcase(name, glob))


def select_strings(log: LogStream, patterns: list[str] | None) -> list[str]:
    """The String signals matching any of ``patterns`` (all when it is empty)."""
    names = string_signals(log)
    if not patterns:
        return names
    return [n for n in names if any(_matches(p, n) for p in patterns)]


def select_columns(log: LogStream, patterns: list[str] | None,
                   also: list[str] | None = None) -> list[Column]:
    """The columns matching any of ``patterns`` (log order); all when ``patterns`` is empty.

    A pattern is a glob over ``instance.variable`` names (``plant.*``, ``*.tau[2]``); a vector's
    base name (``plant.q``) selects all its elements. Brackets are literal, not glob classes.

    ``also`` are more known names (String signals): a pattern that matches one of them only
    is no error.

    Raises
    ------
    InputError
        Naming every pattern that matches nothing, with close matches.
    """
    cols = log.columns()
    if not patterns:
        return cols
    names = [c.name for c in cols]
    chosen: set[str] = set()
    problems = []
    for pat in patterns:
        glob = pat.replace("[", "[[]") if any(ch in pat for ch in "*?") else None
        hit = set()
        for c in cols:
            base = c.name.split("[", 1)[0]
            if pat in (c.name, base) or (glob is not None and fnmatch.fnmatchcase(c.name, glob)):
                hit.add(c.name)
        if not hit and any(_matches(pat, n) for n in also or []):
            continue
        if not hit:
            bases = sorted({n.split("[", 1)[0] for n in names})
            near = difflib.get_close_matches(pat, bases + names, n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            problems.append(f"unknown signal {pat!r}{hint}; signals are INSTANCE.VARIABLE, "
                            f"instances: {', '.join(sorted({c.instance for c in cols}))}")
        chosen |= hit
    if problems:
        raise InputError(problems)
    return [c for c in cols if c.name in chosen]


def iter_columns(log: LogStream, columns: list[Column], window: tuple[int, int] | None
                 ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Yield ``(t_ns, values)`` batches with ``values[:, j]`` = ``columns[j]``.

    ``values`` is column-major: each column is one contiguous array (what Arrow takes as is).
    """
    instances = list(dict.fromkeys(c.instance for c in columns))
    layout = {ch.instance: {c.name: i for i, c in enumerate(ch.columns)}
              for ch in log.data_channels()}
    picks = [(c.instance, layout[c.instance][c.name]) for c in columns]
    for t, blocks in log.iter_frames(instances, window):
        out = np.empty((len(columns), len(t)))
        for j, (inst, i) in enumerate(picks):
            out[j] = blocks[inst][:, i]
        yield t, out.T


def column_types(log: LogStream, columns: list[Column]) -> list[str]:
    """Per column, its JSON Schema type in the log: ``number``, ``integer`` or ``boolean``."""
    props = {ch.instance: (ch.schema or {}).get("properties") or {} for ch in log.data_channels()}
    out = []
    for c in columns:
        p = props.get(c.instance, {}).get(c.key) or {}
        t = (p.get("items") or {}).get("type") if p.get("type") == "array" else p.get("type")
        out.append(t if t in ("integer", "boolean") else "number")
    return out


def _typed(values: np.ndarray, kind: str):
    """A column as its logged type (float64 where an integer column holds a non-finite)."""
    import pyarrow as pa

    col = np.ascontiguousarray(values)
    if kind == "boolean" and np.isfinite(col).all():
        return pa.array(col != 0.0)
    if kind == "integer" and np.isfinite(col).all():
        return pa.array(col.astype(np.int64))
    return pa.array(col)


class _StringValues:
    """String signals' values at given times: the last logged change at or before each."""

    def __init__(self, path: Path, names: list[str]) -> None:
        changes: dict[str, tuple[list[int], list[str]]] = {n: ([], []) for n in names}
        stream = LogStream(path).scan() if names else None
        for ev in stream.events if stream is not None else []:
            data = ev.get("data") if ev.get("kind") == "string" else None
            if isinstance(data, dict) and data.get("signal") in changes:
                ts, vs = changes[data["signal"]]
                ts.append(int(ev["t_ns"]))
                vs.append(str(data.get("value", "")))
        self.names = names
        self.changes = {n: (np.asarray(ts, dtype=np.int64), ["", *vs])
                        for n, (ts, vs) in changes.items()}

    def at(self, t_ns: np.ndarray) -> list[list[str]]:
        """One list of values per signal, one value per time."""
        out = []
        for n in self.names:
            ts, vs = self.changes[n]
            idx = np.searchsorted(ts, t_ns, side="right")  # 0: before the first value
            out.append([vs[i] for i in idx.tolist()])
        return out


def _arrow_table(t_ns: np.ndarray, values: np.ndarray, schema, kinds: list[str] | None = None,
                 strings: _StringValues | None = None):
    import pyarrow as pa

    kinds = kinds or ["number"] * values.shape[1]
    arrays = [pa.array(t_ns / 1e9)]
    arrays += [_typed(values[:, j], kinds[j]) for j in range(values.shape[1])]
    if strings is not None:
        arrays += [pa.array(col, type=pa.string()) for col in strings.at(t_ns)]
    return pa.Table.from_arrays(arrays, schema=schema)


@contextlib.contextmanager
def _destination(path: Path | None, inputs: list[Path]) -> Iterator[Path | None]:
    """Where the table goes: ``None`` for standard output, else :func:`replace_file`'s file."""
    if path is None:
        sys.stdout.flush()  # what was printed before stays before the table
        yield None
        sys.stdout.flush()
        return
    with replace_file(path, inputs) as tmp:
        yield tmp


@dataclass
class ExportResult:
    """What :func:`export` wrote (``path`` is ``None`` for standard output)."""

    path: Path | None
    rows: int
    columns: list[str]
    t_first: float | None
    t_last: float | None
    notes: list[str] = field(default_factory=list)


def export(log_path: str | os.PathLike[str], fmt: str = "csv",
           signals: list[str] | None = None, window: str | None = None,
           out: str | os.PathLike[str] | None = None, batch_rows: int = 16384) -> ExportResult:
    """Write the selected signals of a log to ``out`` (default: the log's name + suffix).

    Parameters
    ----------
    log_path
        The MCAP log (unfinished logs are recovered).
    fmt
        ``"csv"`` or ``"parquet"``.
    signals
        Globs or names (see :func:`select_columns`); default every signal.
    window
        ``"A:B"`` in seconds, both included (either side may be empty).
    out
        Output file; ``"-"`` writes a CSV table to standard output.
    batch_rows
        Rows per Parquet row group, and per block of CSV formatted at once (memory about
        batch_rows x columns x 30 bytes).

    Raises
    ------
    InputError
        Unknown format or signal, bad window, unreadable log, Parquet to standard output.
    """
    if fmt not in FORMATS:
        raise InputError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    to_stdout = out is not None and is_stdout(out)
    if fmt == "parquet":
        refuse_stdout(out, "-o", "a Parquet file cannot be written to a stream (its metadata "
                      "is a footer that readers seek to)",
                      "give a file name (-o run.parquet), or use --format csv to write the "
                      "table to standard output")
    win = parse_window(window)
    log = open_log(log_path, full=False)  # the export pass itself reports the recovery
    string_names = select_strings(log, signals)
    cols = select_columns(log, signals, also=string_names)
    if not cols:
        raise InputError(f"{log.path}: the log has no signals to export"
                         + (" (String signals are exported next to numeric ones)"
                            if string_names else ""))
    kinds = column_types(log, cols)
    strings = _StringValues(Path(log.path), string_names) if string_names else None
    path = Path(out) if out is not None else Path(log.path).with_suffix("." + fmt)
    if not to_stdout:
        check_output(path, [log.path])
    if not to_stdout and path.suffix.lower() in {".mcap", ".csv", ".parquet"} - {"." + fmt}:
        raise InputError(f"-o {path}: a {fmt} file should not be named {path.suffix}; "
                         f"use .{fmt}")
    names = [c.name for c in cols] + string_names
    rows = 0
    t_first = t_last = None
    batches = iter_columns(log, cols, win)
    import pyarrow as pa

    # Arrow writes each float64 in its shortest round-tripping form (as Python's repr does),
    # so CSV values read back exactly; non-finite values are written as nan, inf, -inf.
    fields = [pa.field("time", pa.float64(), metadata={"unit": "s"})]
    arrow_type = {"number": pa.float64(), "integer": pa.int64(), "boolean": pa.bool_()}
    fields += [pa.field(c.name, arrow_type[k],
                        metadata={"unit": c.unit, "causality": c.causality,
                                  "description": c.description})
               for c, k in zip(cols, kinds, strict=True)]
    fields += [pa.field(n, pa.string(), metadata={"type": "String"}) for n in string_names]
    schema = pa.schema(fields, metadata={"source": Path(log.path).name})
    with _destination(None if to_stdout else path, [log.path]) as tmp:
        if fmt == "csv":
            from concurrent.futures import ThreadPoolExecutor

            import pyarrow.compute as pc
            import pyarrow.csv as pacsv

            # Formatting the floats is most of the cost; Arrow's cast runs without the GIL, so
            # the columns are formatted on every core (the text is the writer's own).
            text = pa.schema([pa.field(f.name, pa.string()) for f in schema])
            options = pacsv.WriteOptions(quoting_style="none")
            if strings is not None:  # String values may hold commas and quotes
                text = schema
                options = pacsv.WriteOptions(quoting_style="needed")
            sink = sys.stdout.buffer if tmp is None else str(tmp)
            with pacsv.CSVWriter(sink, text, write_options=options) as writer, \
                    ThreadPoolExecutor(min(8, os.cpu_count() or 1)) as pool:
                csv_t: list[np.ndarray] = []
                csv_v: list[np.ndarray] = []

                def write_csv_rows() -> None:
                    table = _arrow_table(np.concatenate(csv_t), np.concatenate(csv_v), schema,
                                         kinds, strings)
                    if strings is not None:  # Arrow formats the numbers, quotes the text
                        writer.write_table(table)
                    else:
                        columns = list(pool.map(lambda c: pc.cast(c, pa.string()),
                                                table.columns))
                        writer.write_table(pa.Table.from_arrays(columns, schema=text))
                    csv_t.clear()
                    csv_v.clear()

                for t, vals in batches:
                    csv_t.append(t)
                    csv_v.append(vals)
                    rows += len(t)
                    t_first = t[0] / 1e9 if t_first is None else t_first
                    t_last = t[-1] / 1e9
                    if sum(len(x) for x in csv_t) >= batch_rows:
                        write_csv_rows()
                if csv_t:
                    write_csv_rows()
        else:
            import pyarrow.parquet as pq

            pend_t: list[np.ndarray] = []
            pend_v: list[np.ndarray] = []
            n_pend = 0
            # the recovery summary is known after the pass: written as file metadata at the end
            with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:

                def flush() -> None:
                    nonlocal n_pend
                    if n_pend:
                        writer.write_table(_arrow_table(np.concatenate(pend_t),
                                                        np.concatenate(pend_v), schema,
                                                        kinds, strings))
                        pend_t.clear()
                        pend_v.clear()
                        n_pend = 0

                for t, vals in batches:
                    pend_t.append(t)
                    pend_v.append(vals)
                    n_pend += len(t)
                    rows += len(t)
                    t_first = t[0] / 1e9 if t_first is None else t_first
                    t_last = t[-1] / 1e9
                    if n_pend >= batch_rows:
                        flush()
                flush()
                writer.add_key_value_metadata({"recovery": log.recovery.summary()})
    notes = []
    if log.recovery.recovered:
        notes.append(log.recovery.summary())
    if log.dropped_rows:
        notes.append(f"{log.dropped_rows} row(s) present on only some channels were left out")
    if rows == 0:
        notes.append("no samples in the selection" + (f" (window {window})" if window else ""))
    return ExportResult(None if to_stdout else path, rows, names, t_first, t_last, notes)
