"""``robocosim export`` and ``robocosim info`` on logs written by the runner's own MCAP sink.

The logs are made with :class:`runner.log.writer.McapSink` (the writer the master uses) from
known values, so every exported number can be compared with what was logged, bit for bit.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from runner.errors import InputError
from runner.tools.export import export
from runner.tools.info import describe

REPO = Path(__file__).resolve().parents[3]
STEP_NS = 1_000_000

#: column names of the synthetic log, in log order
COLUMNS = ["src.y[1]", "src.y[2]", "src.y[3]", "plant.u[1]", "plant.u[2]", "plant.u[3]",
           "plant.x", "plant.flag"]


def _fields(specs: list[tuple[str, int, bool, str, str, str, list[int]]]) -> list[dict]:
    return [{"key": k, "n": n, "vector": vec, "json": js, "causality": c, "unit": u,
             "description": f"{k} of the test", "slots": slots}
            for k, n, vec, js, c, u, slots in specs]


def write_log(path: Path, n: int = 600, chunk_rows: int = 50, finish: bool = True,
              seed: int = 0, decimation: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A two-instance log of ``n`` rows, one chunk per ``chunk_rows`` rows.

    Returns ``(t_ns, values)`` with ``values[:, j]`` the logged value of ``COLUMNS[j]``.
    """
    from runner.log.writer import McapSink, channel_schema

    rng = np.random.default_rng(seed)
    vals = rng.normal(size=(n, 8)) * 10.0 ** rng.integers(-8, 8, size=(n, 8))
    specials = [-0.0, 5e-324, 1.7976931348623157e308, math.pi, 0.1, 1 / 3, -2.5e-310]
    for i, v in enumerate(specials):
        vals[i % n, i % 7] = v
    vals[:, 7] = rng.integers(0, 2, size=n)  # an Integer output
    vals[n // 3, 6] = math.nan  # a non-finite value is logged as null
    src = _fields([("y", 3, True, "number", "output", "rad", [0, 1, 2])])
    plant = _fields([("u", 3, True, "number", "input", "N.m", [3, 4, 5]),
                     ("x", 1, False, "number", "output", "rad/s", [6]),
                     ("flag", 1, False, "integer", "output", "", [7])])
    header = {
        "path": str(path),
        "compression": "zstd",
        "channels": [
            {"topic": "/src", "instance": "src", "model": "Src", "fields": src,
             "schema": channel_schema("src", "Src", src)},
            {"topic": "/plant", "instance": "plant", "model": "Plant", "fields": plant,
             "schema": channel_schema("plant", "Plant", plant)},
        ],
        "metadata": [("robocosim.run", {"step": "0.001", "step_ns": str(STEP_NS),
                                        "decimation": str(decimation), "start": "0.0",
                                        "stop": str(n / 1000), "order": '["src", "plant"]'}),
                     ("robocosim.scenario", {"path": "test.toml", "resolved": "{}"})],
    }
    sink = McapSink(header)
    sink.attachment("test.toml", "application/toml", b"# test\n")
    t = np.arange(n, dtype=np.int64) * STEP_NS
    for a in range(0, n, chunk_rows):
        sink.block(t[a: a + chunk_rows], vals[a: a + chunk_rows])
        sink.flush()
    sink.event({"t_ns": int(t[-1]), "time": t[-1] / 1e9, "level": "info", "kind": "finished",
                "source": "master", "message": "done"})
    if finish:
        sink.metadata("robocosim.result", {"status": "ok", "steps": n - 1})
        sink.finish()
    else:
        sink.stream.close()
    return t, vals


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Header and float values of an exported CSV (``float`` of every literal)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(x) for x in r] for r in rows[1:]])


def cli(*args: str | Path) -> subprocess.CompletedProcess[str]:
    """Run ``robocosim ARGS`` in a fresh interpreter."""
    return subprocess.run([sys.executable, "-m", "runner.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO, timeout=120,
                          stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray, np.ndarray]:
    path = tmp_path_factory.mktemp("export") / "log.mcap"
    t, vals = write_log(path)
    return path, t, vals


def test_csv_round_trip_is_exact(log: tuple[Path, np.ndarray, np.ndarray],
                                 tmp_path: Path) -> None:
    path, t, vals = log
    res = export(path, "csv", out=tmp_path / "all.csv")
    assert res.rows == len(t) and res.columns == COLUMNS and not res.notes
    header, data = read_csv(tmp_path / "all.csv")
    assert header == ["time", *COLUMNS]
    assert np.array_equal(data[:, 0], t / 1e9)
    assert np.array_equal(data[:, 1:], vals, equal_nan=True)
    assert np.signbit(data[0, 1:]).tolist() == np.signbit(vals[0]).tolist()  # -0.0 kept
    # fmpy reads it as a result (same layout as its write_csv)
    from fmpy.util import read_csv as fmpy_read_csv

    traj = fmpy_read_csv(tmp_path / "all.csv")
    assert list(traj.dtype.names) == ["time", *COLUMNS]
    assert np.array_equal(traj["plant.u[2]"], vals[:, 4])


def test_parquet_round_trip_is_exact(log: tuple[Path, np.ndarray, np.ndarray],
                                     tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    path, t, vals = log
    res = export(path, "parquet", out=tmp_path / "all.parquet", batch_rows=128)
    table = pq.read_table(tmp_path / "all.parquet")
    assert table.column_names == ["time", *COLUMNS] and res.rows == len(t)
    assert np.array_equal(table["time"].to_numpy(), t / 1e9)
    got = np.column_stack([table[c].to_numpy() for c in COLUMNS])
    assert np.array_equal(got, vals, equal_nan=True)
    assert table.schema.field("src.y[1]").metadata[b"unit"] == b"rad"
    assert pq.ParquetFile(tmp_path / "all.parquet").metadata.num_row_groups == 4  # 150 rows


def test_window_and_signal_selection(log: tuple[Path, np.ndarray, np.ndarray],
                                     tmp_path: Path) -> None:
    path, t, vals = log
    res = export(path, "csv", signals=["plant.u", "*.x", "src.y[3]"], window="0.1:0.2",
                 out=tmp_path / "w.csv")
    assert res.columns == ["src.y[3]", "plant.u[1]", "plant.u[2]", "plant.u[3]", "plant.x"]
    _, data = read_csv(tmp_path / "w.csv")
    sel = (t >= 100_000_000) & (t <= 200_000_000)
    assert res.rows == 101 == sel.sum()
    assert np.array_equal(data[:, 0], t[sel] / 1e9)
    assert np.array_equal(data[:, 1:], vals[sel][:, [2, 3, 4, 5, 6]], equal_nan=True)
    res = export(path, "csv", window=":0.0105", out=tmp_path / "w2.csv")
    assert res.rows == 11
    # a window after the end of the data is an error, and no empty file is left behind
    with pytest.raises(InputError, match=r"no samples in the time window 99 s \.\. the end "
                                         r"\(the log's data spans 0 \.\. "):
        export(path, "csv", window="99:", out=tmp_path / "w3.csv")
    assert not (tmp_path / "w3.csv").exists()


def test_unknown_signal_and_bad_options_are_clear_errors(
        log: tuple[Path, np.ndarray, np.ndarray], tmp_path: Path) -> None:
    path, _, _ = log
    with pytest.raises(InputError, match=r"unknown signal 'plant.uu' \(did you mean plant.u"):
        export(path, "csv", signals=["plant.uu"], out=tmp_path / "x.csv")
    with pytest.raises(InputError, match=r"unknown signal 'nothing\.\*'"):
        export(path, "csv", signals=["plant.x", "nothing.*"], out=tmp_path / "x.csv")
    with pytest.raises(InputError, match="expected START:END"):
        export(path, "csv", window="5", out=tmp_path / "x.csv")
    with pytest.raises(InputError, match="END is before START"):
        export(path, "csv", window="5:1", out=tmp_path / "x.csv")
    assert not (tmp_path / "x.csv").exists()
    p = cli("export", path, "--signals", "plant.q", "-o", tmp_path / "x.csv")
    assert p.returncode == 2 and "unknown signal 'plant.q'" in p.stderr
    assert "Traceback" not in p.stderr
    p = cli("export", tmp_path / "missing.mcap")
    assert p.returncode == 2 and "no such log file" in p.stderr
    (tmp_path / "text.mcap").write_text("hello")
    p = cli("info", tmp_path / "text.mcap")
    assert p.returncode == 2 and "not an MCAP log" in p.stderr


def test_info_on_a_finished_log(log: tuple[Path, np.ndarray, np.ndarray]) -> None:
    path, t, _ = log
    text = describe(path)
    assert "file:       finished - finished log, read completely" in text
    assert "scenario:   test.toml" in text
    assert "/src" in text and "/plant" in text and f"{len(t)} messages" in text
    assert "duration:   0 .. 0.599 s" in text and "run:        ok" in text
    assert "events:     finished 1" in text and "test.toml (7 bytes)" in text


def test_cli_export_plot_info(log: tuple[Path, np.ndarray, np.ndarray], tmp_path: Path) -> None:
    path, _, _ = log
    p = cli("export", path, "--format", "parquet", "--signals", "plant.*", "-o",
            tmp_path / "p.parquet")
    assert p.returncode == 0 and "600 rows x 5 signals" in p.stdout, p.stderr
    p = cli("plot", path, "src.y", "plant.x", "-o", tmp_path / "fig.png")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "fig.png").read_bytes()[:4] == b"\x89PNG"
    p = cli("info", path)
    assert p.returncode == 0 and "finished" in p.stdout


def test_csv_to_standard_output(log: tuple[Path, np.ndarray, np.ndarray],
                                tmp_path: Path) -> None:
    """``-o -`` is standard output (the Unix convention): the same bytes as the CSV file, on
    stdout alone, and no file named ``-``."""
    path, _, _ = log
    p = subprocess.run([sys.executable, "-m", "runner.cli", "export", str(path), "-o", "-"],
                       capture_output=True, cwd=tmp_path, timeout=120, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    export(path, "csv", out=tmp_path / "file.csv")
    assert p.stdout == (tmp_path / "file.csv").read_bytes()
    assert not (tmp_path / "-").exists()


def test_parquet_to_standard_output_is_refused(log: tuple[Path, np.ndarray, np.ndarray],
                                               tmp_path: Path) -> None:
    path, _, _ = log
    p = subprocess.run([sys.executable, "-m", "runner.cli", "export", str(path), "--format",
                        "parquet", "-o", "-"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120, stdin=subprocess.DEVNULL)
    assert p.returncode == 2 and p.stdout == "" and "Traceback" not in p.stderr
    assert "Parquet" in p.stderr and "--format csv" in p.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_file_named_dash_needs_a_folder_in_its_path(
        log: tuple[Path, np.ndarray, np.ndarray], tmp_path: Path) -> None:
    path, _, _ = log
    res = export(path, "csv", out=tmp_path / "-")
    assert res.path == tmp_path / "-" and (tmp_path / "-").stat().st_size > 0


def test_plot_units_in_degrees() -> None:
    from runner.tools.plot import display_unit

    assert display_unit("rad") == (180 / math.pi, "deg")
    assert display_unit("rad/s2") == (180 / math.pi, "deg/s2")
    assert display_unit("rad", degrees=False) == (1.0, "rad")
    assert display_unit("N.m") == (1.0, "N.m")


def test_unfinished_log_is_recovered_and_said_so(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    t, vals = write_log(path, finish=False)
    text = describe(path)
    assert "unfinished (recovered)" in text and "no result record" in text
    res = export(path, "csv", out=tmp_path / "k.csv")
    assert res.rows == len(t) and "unfinished log" in res.notes[0]
    _, data = read_csv(tmp_path / "k.csv")
    assert np.array_equal(data[:, 1:], vals, equal_nan=True)
    meta = json.loads(json.dumps(res.columns))
    assert meta == COLUMNS
