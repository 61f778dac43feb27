"""Sweep files (TOML): parsing, checking and expansion into cases.

A sweep file names one or more base scenarios and the values to vary; every case is one
full co-simulation of a base scenario with a set of overrides. Example::

    description = "PID under +-20 % mass error"

    [sweep]
    scenario = "../case2_pid.toml"   # or a list: one grid dimension ("scenario"); also an
                                      # SSP system (.ssp, .ssd; runner.sweep.bases)
    samples = 30                      # random draws (per grid point); 1 if nothing is random
    seed = 2024
    stop = 90.0                       # s, overrides the scenario's horizon (optional)
    plant = "plant"                   # instances whose q and qd give e = q - qd (defaults)
    reference = "source"
    step = 1e-3                       # s, overrides the communication step (optional)
    window = [80.0, 90.0]             # metrics window (s); default: the last 10 s
    recycle_after = 50                # cases per worker child process (0: run in the worker)
    log = true                        # keep each case's MCAP log (default true)
    decimation = 10                   # log decimation (optional)

    [set]                             # fixed overrides for every case
    "plant.max_step" = 5e-5

    [[parameter]]                     # random: uniform, +-20 % around the nominal
    name = "plant.masses"
    distribution = "uniform"
    relative = 0.2
    nominal = [5.0, 3.0, 2.0]         # default: the base scenario's value, else the FMU's start

    [[parameter]]                     # grid: explicit values
    name = "ctrl.Kp"
    values = [[100.0, 100.0, 100.0], [200.0, 200.0, 200.0]]

    [[parameter]]                     # grid: linspace(start, stop, num)
    name = "source.qd_amplitude[1]"
    range = { start = 0.5, stop = 1.0, num = 3 }

Grid parameters (``values``, ``range``, several scenarios) span a Cartesian product; random
parameters are drawn ``samples`` times with ``numpy.random.default_rng(seed)``, and sample
``i`` uses the same draw at every grid point (common random numbers: the controllers of a
robustness study see the same perturbed plants). Vector parameters are drawn element by
element. ``simulation.step`` and ``simulation.stop`` may be varied like any parameter.

Every problem is reported with the sweep file's name and line.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from runner.errors import InputError
from runner.sweep.bases import read_base
from runner.system.toml_file import read_toml

#: Most cases one sweep file may expand to (a range of 1e11 points would need 745 GiB before
#: the first case runs); a bigger study is several sweeps.
MAX_CASES = 1_000_000

_TOP_KEYS = {"description", "sweep", "set", "parameter"}
_SWEEP_KEYS = {
    "scenario", "samples", "seed", "stop", "step", "window", "recycle_after", "log",
    "decimation", "fmu_dir", "name", "plant", "reference",
}  # fmt: skip
_PARAM_KEYS = {
    "name", "values", "range", "distribution", "relative", "nominal", "low", "high", "mean",
    "std", "description",
}  # fmt: skip
DISTRIBUTIONS = ("uniform", "normal", "loguniform")
SIM_PARAMETERS = ("simulation.step", "simulation.stop")
_PARAM_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*\.[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+\])?$")
#: Default length of the metrics window (s), ending at the stop time.
DEFAULT_WINDOW_LENGTH = 10.0


@dataclass(frozen=True)
class ParameterSpec:
    """One varied parameter of a sweep.

    Attributes
    ----------
    name
        ``INSTANCE.VARIABLE`` (``plant.masses``, ``source.qd_amplitude[2]``) or
        ``simulation.step`` / ``simulation.stop``.
    kind
        ``"grid"`` or ``"random"``.
    values
        The grid values (kind ``"grid"``).
    distribution
        ``"uniform"``, ``"normal"`` or ``"loguniform"`` (kind ``"random"``).
    low, high
        Bounds of a uniform / log-uniform draw (scalars or per element).
    mean, std
        Of a normal draw.
    relative
        If set, a uniform draw within ``nominal * (1 -+ relative)``.
    nominal
        Nominal value for ``relative`` (``None``: taken from the base scenario or the FMU).
    line
        Line of the ``[[parameter]]`` table in the sweep file.
    """

    name: str
    kind: str
    values: tuple[Any, ...] = ()
    distribution: str | None = None
    low: Any = None
    high: Any = None
    mean: Any = None
    std: Any = None
    relative: float | None = None
    nominal: Any = None
    line: int = 0


@dataclass(frozen=True)
class CaseSpec:
    """One case of a sweep: a base scenario, its overrides, and where its output goes.

    Everything is plain data (paths as strings) so that it travels to any Dask worker.
    ``scenario_text`` is the base scenario as it was when the sweep was expanded (the case runs
    that text; ``scenario`` is its path, for relative paths inside it). An SSP system has no
    text: the case loads ``load_from`` (an ``.ssp`` archive's copy unpacked in the output
    folder, :mod:`runner.sweep.bases`), or ``scenario`` itself (an ``.ssd``).
    """

    case_id: str
    index: int
    scenario: str
    overrides: dict[str, Any]
    parameters: dict[str, Any]
    stop: float | None
    step: float | None
    window: tuple[float, float] | None
    log_file: str | None
    decimation: int | None
    fmu_dir: str | None
    sample: int | None
    grid_point: int
    plant: str = "plant"
    reference: str = "source"
    scenario_text: str = ""
    load_from: str = ""


@dataclass
class SweepSpec:
    """A parsed and checked sweep file (see the module docstring for the format)."""

    path: Path
    text: str
    name: str
    description: str
    scenarios: list[Path]
    samples: int
    seed: int
    stop: float | None
    step: float | None
    window: tuple[float, float] | None
    recycle_after: int
    log: bool
    decimation: int | None
    fmu_dir: Path | None
    fixed: dict[str, Any]
    parameters: list[ParameterSpec] = field(default_factory=list)
    plant: str = "plant"
    reference: str = "source"
    lines: dict[str, int] = field(default_factory=dict)

    @property
    def grid_parameters(self) -> list[ParameterSpec]:
        """The grid (``values`` / ``range``) parameters, in file order."""
        return [p for p in self.parameters if p.kind == "grid"]

    @property
    def random_parameters(self) -> list[ParameterSpec]:
        """The randomly drawn parameters, in file order."""
        return [p for p in self.parameters if p.kind == "random"]

    def line_of(self, key: str) -> int:
        """Line in the sweep file of a key (``sweep.stop``, ``parameter[2]``), 0 if unknown."""
        return self.lines.get(key, 0)

    def where(self, key: str) -> str:
        """``file:line`` prefix for messages about ``key``."""
        line = self.line_of(key)
        return f"{self.path}:{line}" if line else str(self.path)

    def n_cases(self) -> int:
        """Number of cases the sweep expands to."""
        n = len(self.scenarios)
        for p in self.grid_parameters:
            n *= len(p.values)
        return n * (self.samples if self.random_parameters else 1)

    def cases(
        self,
        out_dir: Path,
        nominals: dict[tuple[str, str], Any] | None = None,
    ) -> list[CaseSpec]:
        """Expand the sweep into its cases.

        Parameters
        ----------
        out_dir
            Output folder of the sweep; each case's log goes to ``out_dir/logs/<case_id>.mcap``.
        nominals
            ``(scenario path, parameter name) -> nominal value`` for ``relative`` parameters
            without an explicit ``nominal`` (see :func:`runner.sweep.dispatch.nominal_values`).

        Returns
        -------
        list of CaseSpec
            In a deterministic order: scenario, then grid values, then samples.
        """
        nominals = nominals or {}
        out_dir = Path(out_dir)
        grid = self.grid_parameters
        rnd = self.random_parameters
        n_samples = self.samples if rnd else 1
        rng = np.random.default_rng(self.seed)
        # Draw the random parameters once, in file order, as unit variates; sample i is row i.
        unit: dict[str, np.ndarray] = {}
        for p in rnd:
            width = _width(p, nominals)
            if p.distribution == "normal":
                unit[p.name] = rng.standard_normal((n_samples, width))
            else:
                unit[p.name] = rng.random((n_samples, width))
        cases: list[CaseSpec] = []
        index = 0
        grid_values = [p.values for p in grid]
        for scen in self.scenarios:
            # A changed base scenario changes its cases' ids (resume re-runs them).
            # Each case carries the scenario's text (or loads an SSP archive's unpacked copy):
            # a file edited during the sweep does not change the cases already sent.
            base = read_base(Path(scen), out_dir)
            scen_hash = base.sha256
            for gp, combo in enumerate(itertools.product(*grid_values)):
                for s in range(n_samples):
                    params: dict[str, Any] = {}
                    for p, v in zip(grid, combo, strict=True):
                        params[p.name] = v
                    for p in rnd:
                        nominal = nominals.get((str(scen), p.name))
                        params[p.name] = _draw(p, unit[p.name][s], nominal)
                    overrides = dict(self.fixed)
                    stop, step = self.stop, self.step
                    for k, v in params.items():
                        if k == "simulation.step":
                            step = float(v)
                        elif k == "simulation.stop":
                            stop = float(v)
                        else:
                            overrides[k] = v
                    window = self.window
                    if window is None and stop is not None:
                        window = (max(0.0, stop - DEFAULT_WINDOW_LENGTH), stop)
                    payload = {
                        "scenario": str(scen),
                        "scenario_sha256": scen_hash,
                        "overrides": overrides,
                        "stop": stop,
                        "step": step,
                        "window": window,
                    }
                    digest = hashlib.sha256(
                        json.dumps(payload, sort_keys=True, default=str).encode()
                    ).hexdigest()[:10]
                    case_id = f"case{index:05d}-{digest}"
                    log = str(out_dir / "logs" / f"{case_id}.mcap") if self.log else None
                    cases.append(
                        CaseSpec(
                            case_id=case_id,
                            index=index,
                            scenario=str(scen),
                            scenario_text=base.text,
                            load_from=str(base.load_from or ""),
                            overrides=overrides,
                            parameters={"scenario": scen.stem, **params},
                            stop=stop,
                            step=step,
                            window=tuple(window) if window is not None else None,
                            log_file=log,
                            decimation=self.decimation,
                            fmu_dir=str(self.fmu_dir) if self.fmu_dir is not None else None,
                            sample=s if rnd else None,
                            grid_point=gp,
                            plant=self.plant,
                            reference=self.reference,
                        )
                    )
                    index += 1
        return cases


# --------------------------------------------------------------------------------------------
# drawing
# --------------------------------------------------------------------------------------------
def _as_array(value: Any) -> np.ndarray:
    return np.atleast_1d(np.asarray(value, dtype=float))


def _width(p: ParameterSpec, nominals: dict[tuple[str, str], Any]) -> int:
    """Number of elements drawn for ``p`` (the longest of its bounds / nominal)."""
    sizes = [_as_array(v).size for v in (p.low, p.high, p.mean, p.std, p.nominal) if v is not None]
    sizes += [_as_array(v).size for (_, name), v in nominals.items() if name == p.name]
    return max(sizes, default=1)


def _draw(p: ParameterSpec, u: np.ndarray, nominal: Any) -> Any:
    """Map unit variates ``u`` (uniform in [0,1) or standard normal) to the parameter's value."""
    n = u.size
    if p.relative is not None:
        nom = _as_array(p.nominal if p.nominal is not None else nominal)
        nom = np.broadcast_to(nom, (n,)) if nom.size == 1 else nom
        lo, hi = nom * (1.0 - p.relative), nom * (1.0 + p.relative)
        x = lo + (hi - lo) * u[: nom.size]
    elif p.distribution == "normal":
        x = _as_array(p.mean) + _as_array(p.std) * u
    elif p.distribution == "loguniform":
        lo, hi = np.log(_as_array(p.low)), np.log(_as_array(p.high))
        x = np.exp(lo + (hi - lo) * u)
    else:
        lo, hi = _as_array(p.low), _as_array(p.high)
        x = lo + (hi - lo) * u
    vector = any(isinstance(v, list) for v in (p.low, p.high, p.mean, p.std, p.nominal, nominal))
    if vector or x.size > 1:
        return [float(v) for v in x]
    return float(x[0])


# --------------------------------------------------------------------------------------------
# parsing
# --------------------------------------------------------------------------------------------
def _key_lines(text: str) -> dict[str, int]:
    """Map ``table.key`` (and ``parameter[i]`` for the i-th ``[[parameter]]``) to line numbers.

    A light scan, enough to point error messages at the right line; it understands table
    headers, arrays of tables and ``key = value`` lines (quoted keys included).
    """
    lines: dict[str, int] = {}
    table = ""
    counts: dict[str, int] = {}
    header = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
    keyval = re.compile(r"""^\s*("[^"]*"|'[^']*'|[A-Za-z0-9_.\-\[\]]+)\s*=""")
    for no, raw in enumerate(text.splitlines(), start=1):
        m = header.match(raw)
        if m:
            name = m.group(2).strip()
            if m.group(1) == "[[":
                i = counts.get(name, 0)
                counts[name] = i + 1
                table = f"{name}[{i}]"
            else:
                table = name
            lines.setdefault(table, no)
            continue
        m = keyval.match(raw)
        if m:
            key = m.group(1).strip("\"'")
            lines.setdefault(f"{table}.{key}" if table else key, no)
    return lines


class _Parser:
    def __init__(self, path: Path, text: str) -> None:
        self.path = path
        self.text = text
        self.lines = _key_lines(text)
        self.problems: list[str] = []

    def err(self, key: str, message: str) -> None:
        line = self.lines.get(key, 0)
        if not line and "." in key:
            line = self.lines.get(key.rsplit(".", 1)[0], 0)
        where = f"{self.path}:{line}" if line else str(self.path)
        self.problems.append(f"{where}: {key}: {message}")

    def number(self, key: str, value: Any, positive: bool = False) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.err(key, f"must be a number, got {value!r}")
            return None
        if not math.isfinite(value):
            self.err(key, f"must be finite, got {value!r}")
            return None
        if positive and value <= 0:
            self.err(key, f"must be > 0, got {value!r}")
            return None
        return float(value)

    def numeric(self, key: str, value: Any) -> bool:
        """Whether ``value`` is a finite number or a non-empty list of them."""
        items = value if isinstance(value, list) else [value]
        if not items:
            self.err(key, "must not be empty")
            return False
        for x in items:
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
                self.err(key, f"must be a finite number or a list of them, got {value!r}")
                return False
        return True


def load_sweep(path: str | Path) -> SweepSpec:
    """Parse and check a sweep file.

    Parameters
    ----------
    path
        The sweep TOML file; relative scenario and FMU paths are resolved against its folder.

    Returns
    -------
    SweepSpec

    Raises
    ------
    InputError
        Listing every problem found, each as ``file:line: key: message``.
    """
    p = Path(path)
    data, text = read_toml(p, "sweep file")
    return parse_sweep(data, p, text)


def parse_sweep(data: dict[str, Any], path: Path, text: str = "") -> SweepSpec:
    """Check a parsed sweep document (see :func:`load_sweep`)."""
    ps = _Parser(path, text)
    for k in data:
        if k not in _TOP_KEYS:
            ps.err(k, f"unknown key (expected one of {sorted(_TOP_KEYS)})")
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        ps.err("sweep", "missing [sweep] table (with at least scenario = ...)")
        sw = {}
    for k in sw:
        if k not in _SWEEP_KEYS:
            ps.err(f"sweep.{k}", f"unknown key (expected one of {sorted(_SWEEP_KEYS)})")
    base = path.parent
    scen_raw = sw.get("scenario")
    scen_list = scen_raw if isinstance(scen_raw, list) else [scen_raw]
    scenarios: list[Path] = []
    if scen_raw is None:
        ps.err("sweep.scenario", "missing (a scenario file, or a list of them)")
    else:
        for s in scen_list:
            if not isinstance(s, str) or not s:
                ps.err("sweep.scenario", f"must be a file name or a list of them, got {s!r}")
                continue
            sp = Path(s)
            sp = (sp if sp.is_absolute() else base / sp).resolve()
            if not sp.is_file():
                ps.err("sweep.scenario", f"scenario file not found: {s}")
            scenarios.append(sp)
        if len({str(s) for s in scenarios}) != len(scenarios):
            ps.err("sweep.scenario", "a scenario is listed twice")

    def integer(key: str, default: int, minimum: int) -> int:
        v = sw.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
            ps.err(f"sweep.{key}", f"must be an integer >= {minimum}, got {v!r}")
            return default
        return v

    samples = integer("samples", 1, 1)
    if samples > MAX_CASES:
        ps.err("sweep.samples", f"{samples:,} samples: at most {MAX_CASES:,}")
        samples = 1
    seed = integer("seed", 0, 0)
    recycle_after = integer("recycle_after", 50, 0)
    stop = ps.number("sweep.stop", sw["stop"], positive=True) if "stop" in sw else None
    step = ps.number("sweep.step", sw["step"], positive=True) if "step" in sw else None
    window: tuple[float, float] | None = None
    if "window" in sw:
        w = sw["window"]
        if not isinstance(w, list) or len(w) != 2 or not ps.numeric("sweep.window", w):
            if isinstance(w, list) and len(w) == 2:
                pass  # already reported by numeric()
            else:
                ps.err("sweep.window", f"must be [start, end] in seconds, got {w!r}")
        elif not w[0] < w[1]:
            ps.err("sweep.window", f"start must be before end, got {w!r}")
        else:
            window = (float(w[0]), float(w[1]))
            if stop is not None and window[1] > stop:
                ps.err("sweep.window", f"ends at {window[1]} s, after the stop time {stop} s")
    log = sw.get("log", True)
    if not isinstance(log, bool):
        ps.err("sweep.log", f"must be true or false, got {log!r}")
        log = True
    decimation = sw.get("decimation")
    if decimation is not None and (
        isinstance(decimation, bool) or not isinstance(decimation, int) or decimation < 1
    ):
        ps.err("sweep.decimation", f"must be an integer >= 1, got {decimation!r}")
        decimation = None
    fmu_dir = None
    if "fmu_dir" in sw:
        if not isinstance(sw["fmu_dir"], str):
            ps.err("sweep.fmu_dir", "must be a folder name")
        else:
            fd = Path(sw["fmu_dir"])
            fmu_dir = (fd if fd.is_absolute() else base / fd).resolve()
    name = sw.get("name", path.stem)
    if not isinstance(name, str) or not name:
        ps.err("sweep.name", "must be a non-empty string")
        name = path.stem
    roles: dict[str, str] = {}
    for key, default in (("plant", "plant"), ("reference", "source")):
        v = sw.get(key, default)
        if not isinstance(v, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", v):
            ps.err(f"sweep.{key}", f"must be an instance name, got {v!r}")
            v = default
        roles[key] = v
    description = data.get("description", "")
    if not isinstance(description, str):
        ps.err("description", "must be a string")
        description = ""

    fixed: dict[str, Any] = {}
    raw_set = data.get("set", {})
    if not isinstance(raw_set, dict):
        ps.err("set", 'must be a table of "INSTANCE.VARIABLE" = value')
        raw_set = {}
    for k, v in raw_set.items():
        if not _PARAM_NAME.fullmatch(k):
            ps.err(f"set.{k}", "expected INSTANCE.VARIABLE (or INSTANCE.VARIABLE[i])")
        elif k.startswith("simulation."):
            ps.err(f"set.{k}", "set the step and stop time in [sweep] (step = ..., stop = ...)")
        else:
            fixed[k] = v

    params: list[ParameterSpec] = []
    raw_params = data.get("parameter", [])
    if not isinstance(raw_params, list):
        ps.err("parameter", "must be an array of tables: [[parameter]]")
        raw_params = []
    seen: set[str] = set()
    for i, rp in enumerate(raw_params):
        spec = _parse_parameter(ps, i, rp, seen)
        if spec is not None:
            params.append(spec)
            if spec.name in fixed:
                ps.err(f"parameter[{i}].name", f"{spec.name} is also fixed in [set]")
    n_cases = len(scenarios) * math.prod(len(p.values) for p in params if p.kind == "grid")
    n_cases *= samples if any(p.kind != "grid" for p in params) else 1
    if n_cases > MAX_CASES:
        ps.err("parameter", f"the sweep expands to {n_cases:,} cases; at most {MAX_CASES:,} "
               "(split it into several sweeps)")
    if ps.problems:
        raise InputError(ps.problems)
    return SweepSpec(
        path=path,
        text=text,
        name=name,
        description=description,
        scenarios=scenarios,
        samples=samples,
        seed=seed,
        stop=stop,
        step=step,
        window=window,
        recycle_after=recycle_after,
        log=log,
        decimation=decimation,
        fmu_dir=fmu_dir,
        fixed=fixed,
        parameters=params,
        lines=ps.lines,
        plant=roles["plant"],
        reference=roles["reference"],
    )


def _parse_parameter(ps: _Parser, i: int, rp: Any, seen: set[str]) -> ParameterSpec | None:
    key = f"parameter[{i}]"
    if not isinstance(rp, dict):
        ps.err(key, "must be a table")
        return None
    ok = True
    for k in rp:
        if k not in _PARAM_KEYS:
            ps.err(f"{key}.{k}", f"unknown key (expected one of {sorted(_PARAM_KEYS)})")
            ok = False
    name = rp.get("name")
    line = ps.lines.get(key, 0)
    if not isinstance(name, str) or not (_PARAM_NAME.fullmatch(name) or name in SIM_PARAMETERS):
        ps.err(f"{key}.name", f"expected INSTANCE.VARIABLE or simulation.step/stop, got {name!r}")
        return None
    if name.startswith("simulation.") and name not in SIM_PARAMETERS:
        ps.err(f"{key}.name", f"only {' and '.join(SIM_PARAMETERS)} can be varied")
        return None
    if name in seen:
        ps.err(f"{key}.name", f"{name} is varied twice")
        ok = False
    seen.add(name)
    modes = [m for m in ("values", "range", "distribution") if m in rp]
    if len(modes) != 1:
        ps.err(key, f"{name}: give exactly one of values, range or distribution (got {modes})")
        return None
    mode = modes[0]
    sim = name in SIM_PARAMETERS
    if mode == "values":
        vals = rp["values"]
        if not isinstance(vals, list) or not vals:
            ps.err(f"{key}.values", "must be a non-empty list")
            return None
        for v in vals:
            if sim and not ps.number(f"{key}.values", v, positive=True):
                return None
            if isinstance(v, float | list) and not ps.numeric(f"{key}.values", v):
                return None
        return ParameterSpec(name, "grid", tuple(vals), line=line) if ok else None
    if mode == "range":
        r = rp["range"]
        if isinstance(r, list) and len(r) == 3:
            r = {"start": r[0], "stop": r[1], "num": r[2]}
        if not isinstance(r, dict) or set(r) != {"start", "stop", "num"}:
            ps.err(f"{key}.range", "must be {start, stop, num} or [start, stop, num]")
            return None
        a = ps.number(f"{key}.range", r["start"])
        b = ps.number(f"{key}.range", r["stop"])
        n = r["num"]
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_CASES:
            ps.err(f"{key}.range", f"num must be an integer from 1 to {MAX_CASES:,}, "
                   f"got {str(n)[:20]}")
            return None
        if a is None or b is None:
            return None
        vals = tuple(float(x) for x in np.linspace(a, b, n))
        if sim and any(v <= 0 for v in vals):
            ps.err(f"{key}.range", "times must be > 0")
            return None
        return ParameterSpec(name, "grid", vals, line=line) if ok else None
    dist = rp["distribution"]
    if dist not in DISTRIBUTIONS:
        ps.err(f"{key}.distribution", f"unknown distribution {dist!r} (one of {DISTRIBUTIONS})")
        return None
    if sim:
        ps.err(f"{key}.name", f"{name} can only take grid values (values or range)")
        return None
    fields: dict[str, Any] = {}
    if "relative" in rp:
        if dist != "uniform":
            ps.err(f"{key}.relative", 'relative is a uniform draw: use distribution = "uniform"')
            return None
        rel = ps.number(f"{key}.relative", rp["relative"], positive=True)
        if rel is None:
            return None
        if rel >= 1:
            ps.err(f"{key}.relative", f"must be < 1 (a fraction of the nominal), got {rel}")
            return None
        for k in ("low", "high", "mean", "std"):
            if k in rp:
                ps.err(f"{key}.{k}", "not used with relative (bounds: nominal*(1-+relative))")
                return None
        nominal = rp.get("nominal")
        if nominal is not None and not ps.numeric(f"{key}.nominal", nominal):
            return None
        fields = {"relative": rel, "nominal": nominal}
    else:
        need = ("mean", "std") if dist == "normal" else ("low", "high")
        for k in need:
            if k not in rp:
                ps.err(key, f"{name}: a {dist} distribution needs {' and '.join(need)}")
                return None
            if not ps.numeric(f"{key}.{k}", rp[k]):
                return None
        a, b = _as_array(rp[need[0]]), _as_array(rp[need[1]])
        if a.size != b.size and 1 not in (a.size, b.size):
            ps.err(key, f"{name}: {need[0]} and {need[1]} have different lengths")
            return None
        if dist == "normal" and np.any(b < 0):
            ps.err(f"{key}.std", "must be >= 0")
            return None
        if dist != "normal" and np.any(b < a):
            ps.err(f"{key}.high", "must be >= low")
            return None
        if dist == "loguniform" and np.any(a <= 0):
            ps.err(f"{key}.low", "a log-uniform draw needs low > 0")
            return None
        if "nominal" in rp:
            ps.err(f"{key}.nominal", "only used with relative")
            return None
        fields = {need[0]: rp[need[0]], need[1]: rp[need[1]]}
    if not ok:
        return None
    return ParameterSpec(name, "random", distribution=dist, line=line, **fields)
