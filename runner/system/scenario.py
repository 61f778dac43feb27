"""Scenario files (TOML): parsing, overrides and resolution into a checked system.

The format is documented in the README ("Running co-simulations"). In short::

    connections = ["source.qd -> ctrl.qd", "ctrl.tau -> plant.tau", "plant.q -> ctrl.q"]

    [simulation]
    start = 0.0            # s
    stop = 90.0            # s
    step = 1e-4            # s (a whole number of nanoseconds)
    algorithm = "gauss-seidel"   # or "jacobi"
    order = ["source", "ctrl", "plant"]   # optional (Gauss-Seidel); derived when absent

    [instances.plant]
    fmu = "Robot3Dof"      # a name looked up in the FMU folder, or a path to a .fmu file
    [instances.plant.parameters]
    "q0" = [0.0, 0.0, 0.0]

    [logging]
    file = "run.mcap"
    decimation = 1
    signals = ["plant", "ctrl.tau"]   # optional; default: every input and output
    rows_channel = true    # optional; false: no binary copy of the rows (smaller, slower to read)

    [roles]                # optional; for studies, not the master (see runner.study.roles)
    plant = "plant.q"
    reference = "source.qd"

:func:`load_scenario` parses a file into a :class:`Scenario` (overridable), and
:meth:`Scenario.resolve` checks everything against the FMUs' model descriptions, collecting
*all* problems into one :class:`runner.errors.InputError` before anything is instantiated.
"""

from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any

from runner.errors import InputError
from runner.system.fmu_archive import UnsafeArchiveError
from runner.system.fmu_model import NUMERIC_TYPES, FmuInterface, Variable, read_interface
from runner.system.model import ALGORITHMS, Connection, InstanceSpec, LogSpec, System
from runner.system.ordering import AlgebraicLoopError, derive_order, feedthrough_outputs
from runner.system.toml_file import read_toml
from runner.timebase import seconds_to_ns

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_TOP_KEYS = {
    "simulation", "instances", "connections", "logging", "events", "description", "roles",
}
#: ``[roles]``: signals a study tracks (the master itself does not use them)
_ROLE_KEYS = ("plant", "reference", "speed", "controller")
_SIM_KEYS = {"start", "stop", "step", "algorithm", "order", "fmu_dir", "order_delay"}
_INST_KEYS = {"fmu", "parameters", "logging_on", "description"}
#: an instance that plays a recorded signal (runner.system.signal_fmu) instead of an FMU
_SIGNAL_KEYS = {"signal", "channel", "interpolation"}
_LOG_KEYS = {"file", "decimation", "signals", "enabled", "compression", "rows_channel"}
_EVENT_KEYS = {"limit_signals"}
#: Environment variable naming the folder where bare FMU names (``fmu = "Robot3Dof"``) are found.
FMU_DIR_ENV = "ROBOCOSIM_FMU_DIR"
#: Default FMU folder for bare names, relative to the scenario file.
DEFAULT_FMU_DIR = "../build/fmus"


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------
def parse_value_text(text: str) -> Any:
    """Parse an override value written as TOML (``1.5``, ``true``, ``[1, 2, 3]``, ``"s"``).

    A bare word that is not valid TOML is taken as a string.
    """
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def check_value(var: Variable, value: Any) -> str | None:
    """Problem text if ``value`` cannot be given to ``var`` (type, finiteness, range), else None.

    Used for scenario start values and for ``--set`` overrides of replay.
    """
    t = var.type
    if t == "Real":
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"wrong value type: {var.name} is Real, got {type(value).__name__} {value!r}"
        if not math.isfinite(float(value)):
            return f"wrong value: {var.name} must be finite, got {value!r}"
    elif t in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not isinstance(value, int):
            return f"wrong value type: {var.name} is {t}, got {type(value).__name__} {value!r}"
        if not -(2**31) <= value < 2**31:
            return f"wrong value: {var.name} is out of the 32-bit Integer range"
    elif t == "Boolean":
        if not isinstance(value, bool):
            return f"wrong value type: {var.name} is Boolean, got {type(value).__name__} {value!r}"
    elif t == "String":
        if not isinstance(value, str):
            return f"wrong value type: {var.name} is String, got {type(value).__name__} {value!r}"
    return None


def coerce_value(var: Variable, value: Any) -> Any:
    """``value`` (already accepted by :func:`check_value`) as ``var``'s Python type."""
    if var.type == "Real":
        return float(value)
    return value


def assign_values(vs: list[Variable], key: str, value: Any) -> tuple[dict[str, Any], list[str]]:
    """Values by FMI name for ``key`` (one variable, or the vector ``vs``), and the problems.

    A vector takes a list of its length; every element is checked with :func:`check_value`.
    """
    if len(vs) > 1 or (vs[0].index is not None and key != vs[0].name):
        if not isinstance(value, list):
            return {}, [f"wrong value type: {key!r} is a vector of {len(vs)}; give a list"]
        if len(value) != len(vs):
            return {}, [f"wrong length: {key!r} has {len(vs)} elements, got {len(value)}"]
        pairs = list(zip(vs, value, strict=True))
    else:
        pairs = [(vs[0], value)]
    out: dict[str, Any] = {}
    problems = []
    for v, x in pairs:
        problem = check_value(v, x)
        if problem:
            problems.append(problem)
        else:
            out[v.name] = coerce_value(v, x)
    return out, problems


def _index_out_of_range(iface: FmuInterface, ref: str) -> str | None:
    """``"index out of range ..."`` if ``ref`` is ``base[i]`` of a vector without element i."""
    m = re.fullmatch(r"(\w+)\[(-?\d+)\]", ref.strip())
    if m is None or m.group(1) not in iface.fields:
        return None
    n = len(iface.fields[m.group(1)])
    return (f"index out of range: {m.group(1)!r} of {iface.model_name} has elements "
            f"{m.group(1)}[1]..{m.group(1)}[{n}], got {ref.strip()!r}")


def _closest(name: str, options: list[str]) -> str:
    import difflib

    near = difflib.get_close_matches(name, options, n=3)
    return f" (did you mean {', '.join(near)}?)" if near else ""


# --------------------------------------------------------------------------------------------
# scenario (unresolved)
# --------------------------------------------------------------------------------------------
class Scenario:
    """A parsed, not yet checked scenario. Change it, then :meth:`resolve` it.

    Parameters
    ----------
    data
        The TOML document as a dict.
    path
        The scenario file (relative FMU and log paths are resolved against its folder).
    text
        The file's text (stored as an attachment of the log).
    """

    def __init__(self, data: dict[str, Any], path: Path | None = None, text: str = "") -> None:
        self.data = data
        self.path = path
        self.text = text
        self.fmu_dir: Path | None = None
        #: where a value set with :meth:`set` came from, by ``(instance, key)``
        self.origins: dict[tuple[str, str], str] = {}
        #: keys set with :meth:`set` (not in the file: their problems carry no line number)
        self.overridden: set[tuple[str, str]] = set()

    # -- overrides ---------------------------------------------------------------------------
    def set(self, name: str, value: Any, origin: str | None = None) -> None:
        """Set a parameter or start value: ``set("plant.q0", [0, 0, 0])``.

        ``value`` may be a Python value or TOML text (``"[0.1, 0.2, 0.3]"``) when it is a string
        that parses as TOML. Problems (unknown instance or variable, wrong type) are reported
        by :meth:`resolve`, naming ``origin`` (e.g. ``"--set"``) as the place the value came
        from; without one they name the scenario key (which a sweep maps to its own line).
        """
        inst, sep, var = name.partition(".")
        if not sep or not inst or not var:
            raise InputError(f"--set {name}: expected INSTANCE.VARIABLE=VALUE")
        if isinstance(value, str):
            value = parse_value_text(value)
        instances = self.data.setdefault("instances", {})
        if not isinstance(instances, dict) or inst not in instances:
            known = ", ".join(instances) if isinstance(instances, dict) else ""
            raise InputError(f"--set {name}: unknown instance {inst!r} (instances: {known})")
        spec = instances[inst]
        if not isinstance(spec, dict):
            raise InputError(f"--set {name}: instance {inst!r} is not a table")
        spec.setdefault("parameters", {})[var] = value
        if origin is not None:
            self.origins[(inst, var)] = origin
        else:
            self.origins.pop((inst, var), None)
        self.overridden.add((inst, var))

    @property
    def simulation(self) -> dict[str, Any]:
        """The ``[simulation]`` table (created if absent)."""
        return self.data.setdefault("simulation", {})

    @property
    def stop(self) -> Any:
        """Stop time in seconds."""
        return self.simulation.get("stop")

    @stop.setter
    def stop(self, value: float) -> None:
        self.simulation["stop"] = value

    @property
    def step(self) -> Any:
        """Communication step in seconds."""
        return self.simulation.get("step")

    @step.setter
    def step(self, value: float) -> None:
        self.simulation["step"] = value

    @property
    def log_file(self) -> Any:
        """Log file path (``[logging] file``)."""
        return self.data.get("logging", {}).get("file")

    @log_file.setter
    def log_file(self, value: str | os.PathLike[str] | None) -> None:
        log = self.data.setdefault("logging", {})
        if value is None:
            log["enabled"] = False
        else:
            log["file"] = os.fspath(value)
            log["enabled"] = True

    def copy(self) -> Scenario:
        """A deep copy (for sweeps)."""
        s = Scenario(copy.deepcopy(self.data), self.path, self.text)
        s.fmu_dir = self.fmu_dir
        s.origins = dict(self.origins)
        s.overridden = set(self.overridden)
        return s

    # -- resolution --------------------------------------------------------------------------
    def _base(self) -> Path:
        return self.path.parent if self.path is not None else Path.cwd()

    def _fmu_path(self, ref: str) -> Path:
        p = Path(ref)
        if p.suffix.lower() != ".fmu" and len(p.parts) == 1:
            if self.fmu_dir is not None:
                folder = Path(self.fmu_dir)
            elif os.environ.get(FMU_DIR_ENV):
                folder = Path(os.environ[FMU_DIR_ENV])
            else:
                sim = self.data.get("simulation", {})
                rel = sim.get("fmu_dir", DEFAULT_FMU_DIR) if isinstance(sim, dict) else None
                folder = self._base() / str(rel or DEFAULT_FMU_DIR)
            return folder / f"{ref}.fmu"
        return p if p.is_absolute() else self._base() / p

    def resolve(self) -> System:
        """Check the scenario against the FMUs and return the :class:`System`.

        Raises
        ------
        InputError
            Listing every problem found (nothing is instantiated).
        """
        return _Resolver(self).run()


#: File suffixes read as an SSP system rather than a TOML scenario.
SSP_SUFFIXES = (".ssp", ".ssd")


def is_ssp(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` names an SSP system (an ``.ssp`` archive or an ``.ssd`` file)."""
    return Path(path).suffix.lower() in SSP_SUFFIXES


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Parse a scenario file (TOML syntax only; see :meth:`Scenario.resolve` for the rest).

    An ``.ssp`` archive or an ``.ssd`` file is read as an SSP system instead
    (:func:`runner.system.ssp_import.read_ssp`).

    Raises
    ------
    InputError
        The file is missing or is not valid TOML (the message carries line and column).
    """
    p = Path(path)
    if is_ssp(p):  # an SSP system (runner.system.ssp_import)
        from runner.system.ssp_import import read_ssp

        data, text = read_ssp(p)
        return Scenario(data, p, text)
    data, text = read_toml(p, "scenario file")
    return Scenario(data, p, text)


class _Resolver:
    """Collects every problem of a scenario (one pass, nothing instantiated)."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        self.where = str(sc.path) if sc.path is not None else "scenario"
        self.problems: list[str] = []

    def err(self, where: str, text: str) -> None:
        self.problems.append(f"{self.where}: {where}: {text}")

    def run(self) -> System:
        data = self.sc.data
        if not isinstance(data, dict):
            raise InputError(f"{self.where}: not a table")
        for k in data:
            if k not in _TOP_KEYS:
                self.err(k, f"unknown key{_closest(k, sorted(_TOP_KEYS))}")
        sim = data.get("simulation", {})
        if not isinstance(sim, dict):
            self.err("simulation", "must be a table")
            sim = {}
        start_ns, stop_ns, step_ns = self._times(sim)
        algorithm = sim.get("algorithm", "gauss-seidel")
        if algorithm not in ALGORITHMS:
            self.err("simulation.algorithm",
                     f"unknown algorithm {algorithm!r} (one of {ALGORITHMS})")
        instances = self._instances(data.get("instances"))
        conns = self._connections(data.get("connections", []), instances)
        order, order_source = self._order(sim, instances, conns, algorithm)
        log = self._logging(data.get("logging", {}), instances)
        limits = self._limits(data.get("events", {}), instances)
        roles = self._roles(data.get("roles", {}), instances)
        if self.problems:
            raise InputError(self.problems)
        assert start_ns is not None and stop_ns is not None and step_ns is not None
        resolved = {
            "simulation": {
                "start": start_ns / 1e9,
                "stop": stop_ns / 1e9,
                "step": step_ns / 1e9,
                "step_ns": step_ns,
                "algorithm": algorithm,
                "order": order,
                "order_source": order_source,
                **({"order_delay": True} if sim.get("order_delay") is True else {}),
            },
            "instances": {
                n: {
                    "fmu": str(i.fmu.path),
                    "model": i.fmu.model_name,
                    "guid": i.fmu.guid,
                    "sha256": i.fmu.sha256,
                    "start_values": i.start_values,
                }
                for n, i in instances.items()
                if i is not None
            },
            "connections": [str(c) for c in conns],
            "logging": {
                "file": str(log.path) if log.path else None,
                "decimation": log.decimation,
                "fields": log.fields,
                "rows_channel": log.rows_channel,
                **({"strings": log.strings} if log.strings else {}),
            },
        }
        if roles:
            resolved["roles"] = roles
        return System(
            instances={n: i for n, i in instances.items() if i is not None},
            connections=conns,
            algorithm=algorithm,
            order=order,
            order_source=order_source,
            start_ns=start_ns,
            stop_ns=stop_ns,
            step_ns=step_ns,
            log=log,
            limit_signals=limits,
            scenario_path=self.sc.path,
            scenario_text=self.sc.text,
            resolved=resolved,
        )

    # -- pieces ------------------------------------------------------------------------------
    def _times(self, sim: dict[str, Any]) -> tuple[int | None, int | None, int | None]:
        for k in sim:
            if k not in _SIM_KEYS:
                self.err(f"simulation.{k}", f"unknown key{_closest(k, sorted(_SIM_KEYS))}")
        out: dict[str, int | None] = {}
        for key, default in (("start", 0.0), ("stop", None), ("step", None)):
            v = sim.get(key, default)
            if v is None:
                self.err(f"simulation.{key}", "missing (seconds)")
                out[key] = None
                continue
            try:
                out[key] = seconds_to_ns(v)
            except ValueError as exc:
                self.err(f"simulation.{key}", f"bad time: {exc}")
                out[key] = None
        start, stop, step = out["start"], out["stop"], out["step"]
        if step is not None and step <= 0:
            self.err("simulation.step", f"step must be > 0, got {sim.get('step')!r}")
            step = None
        if start is not None and stop is not None and stop <= start:
            self.err(
                "simulation.stop",
                f"stop time {sim.get('stop')!r} must be after start time {sim.get('start', 0.0)!r}",
            )
            stop = None
        if start is not None and stop is not None and step is not None:
            if (stop - start) % step:
                self.err(
                    "simulation.stop",
                    f"stop - start = {(stop - start) / 1e9} s is not a whole number of steps "
                    f"of {step / 1e9} s",
                )
        return start, stop, step

    def _instances(self, raw: Any) -> dict[str, InstanceSpec | None]:
        out: dict[str, InstanceSpec | None] = {}
        if not isinstance(raw, dict) or not raw:
            self.err("instances", "no FMU instances ([instances.NAME] tables with fmu = ...)")
            return out
        for name, spec in raw.items():
            where = f"instances.{name}"
            if not _NAME.fullmatch(name):
                self.err(where, "instance names must be identifiers (letters, digits, _)")
            if not isinstance(spec, dict):
                self.err(where, "must be a table")
                out[name] = None
                continue
            for k in spec:
                if k not in _INST_KEYS | _SIGNAL_KEYS:
                    self.err(f"{where}.{k}",
                             f"unknown key{_closest(k, sorted(_INST_KEYS | _SIGNAL_KEYS))}")
            if "signal" in spec:
                spec = self._signal(where, spec)
                if spec is None:
                    out[name] = None
                    continue
            ref = spec.get("fmu")
            if not isinstance(ref, str) or not ref:
                self.err(f"{where}.fmu", "missing (a .fmu path or an FMU name)")
                out[name] = None
                continue
            path = self.sc._fmu_path(ref)
            if not path.is_file():
                bare = Path(ref).suffix.lower() != ".fmu" and len(Path(ref).parts) == 1
                hint = (f"; build the FMUs into that folder with `robocosim build --out "
                        f"{path.parent}`" if bare else "")
                self.err(f"{where}.fmu", f"FMU file not found: {path}{hint}")
                out[name] = None
                continue
            try:
                iface = read_interface(path)
            except UnsafeArchiveError as exc:
                self.err(f"{where}.fmu", f"{path}: {exc}")
                out[name] = None
                continue
            starts = self._parameters(name, iface, spec.get("parameters", {}))
            logging_on = spec.get("logging_on", True)
            if not isinstance(logging_on, bool):
                self.err(f"{where}.logging_on", "must be true or false")
                logging_on = True
            out[name] = InstanceSpec(name, iface, starts, logging_on)
        return out

    def _signal(self, where: str, spec: dict[str, Any]) -> dict[str, Any] | None:
        """``spec`` with ``fmu`` = the generated FMU playing its ``signal``, or None."""
        from runner.system.signal_fmu import signal_fmu

        if "fmu" in spec:
            self.err(where, "give fmu or signal, not both")
            return None
        sig, channel = spec.get("signal"), spec.get("channel")
        interpolation = spec.get("interpolation", "linear")
        if not isinstance(sig, str) or not sig:
            self.err(f"{where}.signal", "must be a file name (.csv, .parquet or .mcap)")
            return None
        if channel is not None and not isinstance(channel, str):
            self.err(f"{where}.channel", "must be an instance name")
            return None
        path = Path(sig) if Path(sig).is_absolute() else self._base_dir() / sig
        try:
            fmu = signal_fmu(path, channel, str(interpolation))
        except InputError as exc:
            for problem in exc.problems:
                self.err(f"{where}.signal", problem)
            return None
        return {k: v for k, v in spec.items() if k not in _SIGNAL_KEYS} | {"fmu": str(fmu)}

    def _base_dir(self) -> Path:
        return self.sc.path.parent if self.sc.path is not None else Path.cwd()

    def _parameters(self, name: str, iface: FmuInterface, raw: Any) -> dict[str, Any]:
        where = f"instances.{name}"
        starts: dict[str, Any] = {}
        if not isinstance(raw, dict):
            self.err(f"{where}.parameters", "must be a table")
            return starts
        settable = sorted(
            {v.base if v.index is not None else v.name for v in iface.variables.values()
             if v.settable}
        )
        for key, value in raw.items():
            w = f"{where}.parameters.{key}"
            origin = self.sc.origins.get((name, key))

            def err(text: str, w: str = w, origin: str | None = origin, key: str = key,
                    value: Any = value) -> None:
                if origin is None:
                    line = (None if (name, key) in self.sc.overridden
                            else _line_of(self.sc.text, f"instances.{name}.parameters", key))
                    at = f"{self.where}:{line}" if line else self.where
                    self.problems.append(f"{at}: {w}: {text}")
                else:
                    self.problems.append(f"{origin} {name}.{key}={value!r}: {text}")

            vs = iface.lookup(key)
            if vs is None and (oor := _index_out_of_range(iface, key)):
                err(oor)
                continue
            if vs is None:
                err(f"unknown parameter {key!r} of {iface.model_name}{_closest(key, settable)}")
                continue
            bad = [v for v in vs if not v.settable]
            if bad:
                err(f"{key!r} is not a parameter or input of {iface.model_name} "
                    f"({bad[0].why_not_settable()})")
                continue
            values, problems = assign_values(vs, key, value)
            for v in vs:
                items = dict(v.items)
                if v.name in values and v.type == "Enumeration" and items:
                    if values[v.name] not in items:
                        problems.append(
                            f"wrong value: {values.pop(v.name)!r} is not an item of {v.name}'s "
                            f"type {v.declared_type or 'Enumeration'} (items: "
                            + ", ".join(f"{n} = {i}" for i, n in items.items()) + ")")
            for problem in problems:
                err(problem)
            starts.update(values)
        return starts

    def _endpoint(
        self, where: str, text: str, instances: dict[str, InstanceSpec | None]
    ) -> tuple[str, list[Variable]] | None:
        inst, sep, var = text.strip().partition(".")
        if not sep or not var:
            self.err(where, f"{text.strip()!r}: expected INSTANCE.VARIABLE")
            return None
        if inst not in instances:
            self.err(where, f"unknown instance {inst!r}{_closest(inst, list(instances))}")
            return None
        spec = instances[inst]
        if spec is None:
            return None  # its FMU problem is already reported
        vs = spec.fmu.lookup(var)
        if vs is None and (oor := _index_out_of_range(spec.fmu, var)):
            self.err(where, oor)
            return None
        if vs is None:
            names = list(spec.fmu.fields)
            self.err(where, f"unknown variable {var!r} of {inst} ({spec.fmu.model_name})"
                     f"{_closest(var, names)}")
            return None
        return inst, vs

    def _connections(
        self, raw: Any, instances: dict[str, InstanceSpec | None]
    ) -> list[Connection]:
        conns: list[Connection] = []
        if not isinstance(raw, list):
            self.err("connections", 'must be a list of "a.x -> b.y" strings')
            return conns
        driven: dict[tuple[str, str], str] = {}
        for i, item in enumerate(raw):
            where = f"connections[{i}]"
            if isinstance(item, dict) and set(item) == {"from", "to"}:
                item = f"{item['from']} -> {item['to']}"
            if not isinstance(item, str) or item.count("->") != 1:
                self.err(where, f'{item!r}: expected "INSTANCE.OUTPUT -> INSTANCE.INPUT"')
                continue
            where = f"{where} {item!r}"
            left, right = item.split("->")
            a = self._endpoint(where, left, instances)
            b = self._endpoint(where, right, instances)
            if a is None or b is None:
                continue
            (src, svs), (dst, dvs) = a, b
            sk, dk = svs[0].causality, dvs[0].causality
            ok = True
            if sk == "input" and dk == "input":
                self.err(where, "input-to-input connection (the left side must be an output)")
                ok = False
            elif sk == "output" and dk == "output":
                self.err(where, "output-to-output connection (the right side must be an input)")
                ok = False
            else:
                if any(v.causality != "output" for v in svs):
                    self.err(where, f"left side {src}.{svs[0].base} is a {sk}, not an output")
                    ok = False
                if any(v.causality != "input" for v in dvs):
                    self.err(where, f"right side {dst}.{dvs[0].base} is a {dk}, not an input")
                    ok = False
            if not ok:
                continue
            if len(svs) != len(dvs):
                self.err(where, f"size mismatch: {len(svs)} elements -> {len(dvs)} elements")
                continue
            for sv, dv in zip(svs, dvs, strict=True):
                if sv.type != dv.type:
                    self.err(where, f"type mismatch: {src}.{sv.name} is {sv.type}, "
                             f"{dst}.{dv.name} is {dv.type}")
                    ok = False
                    break
            if not ok:
                continue
            for sv, dv in zip(svs, dvs, strict=True):
                key = (dst, dv.name)
                if key in driven:
                    self.err(where, f"input {dst}.{dv.name} is driven twice "
                             f"(already by {driven[key]})")
                    continue
                driven[key] = f"{src}.{sv.name}"
                conns.append(Connection(src, sv, dst, dv))
        return conns

    def _order(
        self,
        sim: dict[str, Any],
        instances: dict[str, InstanceSpec | None],
        conns: list[Connection],
        algorithm: str,
    ) -> tuple[list[str], str]:

        names = list(instances)
        declared = sim.get("order")
        if declared is not None:
            if not isinstance(declared, list) or not all(isinstance(x, str) for x in declared):
                self.err("simulation.order", "must be a list of instance names")
                return names, "declaration"
            unknown = [x for x in declared if x not in instances]
            missing = [x for x in names if x not in declared]
            dup = sorted({x for x in declared if declared.count(x) > 1})
            if unknown:
                self.err("simulation.order", f"unknown instance(s) {unknown}")
            if missing:
                self.err("simulation.order", f"instance(s) missing from the order: {missing}")
            if dup:
                self.err("simulation.order", f"instance(s) listed twice: {dup}")
            if not (unknown or missing or dup) and algorithm == "gauss-seidel":
                self._check_declared_order(sim, declared, instances, conns)
            return list(declared), "declared"
        if any(i is None for i in instances.values()):
            return names, "declaration"
        ifaces = {n: i.fmu for n, i in instances.items() if i is not None}
        try:
            return derive_order(names, ifaces, conns), "derived"
        except AlgebraicLoopError as exc:
            if algorithm == "gauss-seidel":
                self.err("simulation.order",
                         f"{exc}; declare an order or use algorithm = \"jacobi\"")
            return names, "declaration"

    def _check_declared_order(self, sim: dict[str, Any], declared: list[str],
                              instances: dict[str, InstanceSpec | None],
                              conns: list[Connection]) -> None:
        """A Gauss-Seidel order that visits a consumer before the producer of a feedthrough
        link delays that link by one step; refused unless ``order_delay = true`` asks for it."""
        allow = sim.get("order_delay", False)
        if not isinstance(allow, bool):
            self.err("simulation.order_delay", f"must be true or false, got {allow!r}")
            return
        if allow or any(i is None for i in instances.values()):
            return
        pos = {n: i for i, n in enumerate(declared)}
        ft = {n: feedthrough_outputs(i.fmu, n, conns)
              for n, i in instances.items() if i is not None}
        late = [c for c in conns
                if c.src != c.dst and c.src_var.name in ft[c.src] and pos[c.dst] < pos[c.src]]
        for c in late:
            self.err("simulation.order",
                     f"{c.dst} is visited before {c.src}, but {c} is a direct-feedthrough link "
                     f"({c.src}.{c.src_var.name} depends on an input of {c.src}): "
                     f"{c.dst} would get it one step late. Put {c.src} before {c.dst}, leave "
                     "the order out (derived from the feedthrough), or set order_delay = true "
                     "to accept the delay")

    def _logging(self, raw: Any, instances: dict[str, InstanceSpec | None]) -> LogSpec:
        if not isinstance(raw, dict):
            self.err("logging", "must be a table")
            raw = {}
        for k in raw:
            if k not in _LOG_KEYS:
                self.err(f"logging.{k}", f"unknown key{_closest(k, sorted(_LOG_KEYS))}")
        enabled = raw.get("enabled", True)
        if not isinstance(enabled, bool):
            self.err("logging.enabled", "must be true or false")
            enabled = True
        file = raw.get("file")
        path: Path | None = None
        if enabled:
            if file is None:
                stem = self.sc.path.stem if self.sc.path is not None else "run"
                path = Path(f"{stem}.mcap")
            elif not isinstance(file, str) or not file:
                self.err("logging.file", "must be a file name")
            else:
                path = Path(file)
        dec = raw.get("decimation", 1)
        if isinstance(dec, bool) or not isinstance(dec, int) or dec < 1:
            self.err("logging.decimation", f"must be an integer >= 1, got {dec!r}")
            dec = 1
        comp = raw.get("compression", "zstd")
        if comp not in ("zstd", "lz4", "none"):
            self.err("logging.compression", f"must be zstd, lz4 or none, got {comp!r}")
            comp = "zstd"
        rows = raw.get("rows_channel", True)
        if not isinstance(rows, bool):
            self.err("logging.rows_channel", f"must be true or false, got {rows!r}")
            rows = True
        fields: dict[str, list[str]] = {}
        strings: dict[str, list[str]] = {}
        for n, spec in instances.items():
            if spec is not None:
                fields[n] = _io_fields(spec.fmu)
                strings[n] = _string_io(spec.fmu)
        signals = raw.get("signals")
        if signals is not None:
            if not isinstance(signals, list) or not all(isinstance(s, str) for s in signals):
                self.err("logging.signals", "must be a list of INSTANCE or INSTANCE.VARIABLE")
            else:
                chosen: dict[str, list[str]] = {}
                chosen_strings: dict[str, list[str]] = {}
                for s in signals:
                    inst, _, var = s.partition(".")
                    if inst not in instances:
                        self.err("logging.signals", f"unknown instance {inst!r} in {s!r}")
                        continue
                    spec = instances[inst]
                    if spec is None:
                        continue
                    if not var:
                        chosen[inst] = list(fields[inst])
                        chosen_strings[inst] = list(strings[inst])
                        continue
                    if var in strings[inst]:
                        lst = chosen_strings.setdefault(inst, [])
                        if var not in lst:
                            lst.append(var)
                        continue
                    vs = spec.fmu.lookup(var)
                    if vs is None or vs[0].base not in fields[inst]:
                        self.err("logging.signals", f"unknown input or output {var!r} of {inst}")
                        continue
                    lst = chosen.setdefault(inst, [])
                    if vs[0].base not in lst:
                        lst.append(vs[0].base)
                fields = chosen
                strings = chosen_strings
        strings = {n: vs for n, vs in strings.items() if vs}
        return LogSpec(path, dec, fields, comp, rows, strings)

    def _roles(self, raw: Any, instances: dict[str, InstanceSpec | None]) -> dict[str, str]:
        """The ``[roles]`` table, checked: each signal an existing instance's output."""
        if not isinstance(raw, dict):
            self.err("roles", "must be a table")
            return {}
        out: dict[str, str] = {}
        sizes: dict[str, int] = {}
        for k, v in raw.items():
            w = f"roles.{k}"
            if k not in _ROLE_KEYS:
                self.err(w, f"unknown key{_closest(k, list(_ROLE_KEYS))}")
            elif not isinstance(v, str) or not v:
                self.err(w, "must be a string (INSTANCE.OUTPUT, or INSTANCE for controller)")
            elif k == "controller":
                if v not in instances:
                    self.err(w, f"unknown instance {v!r}{_closest(v, list(instances))}")
                else:
                    out[k] = v
            else:
                found = self._endpoint(w, v, instances)
                if found is None:
                    continue
                if found[1][0].causality != "output":
                    self.err(w, f"{v!r} is not an output (causality {found[1][0].causality})")
                    continue
                out[k] = v.strip()
                sizes[k] = len(found[1])
        if {"plant", "reference"} <= sizes.keys() and sizes["plant"] != sizes["reference"]:
            self.err("roles", f"plant {out['plant']!r} has {sizes['plant']} elements but "
                     f"reference {out['reference']!r} has {sizes['reference']}")
        return out

    def _limits(
        self, raw: Any, instances: dict[str, InstanceSpec | None]
    ) -> list[tuple[str, Variable]]:
        out: list[tuple[str, Variable]] = []
        if not isinstance(raw, dict):
            self.err("events", "must be a table")
            return out
        for k in raw:
            if k not in _EVENT_KEYS:
                self.err(f"events.{k}", f"unknown key{_closest(k, sorted(_EVENT_KEYS))}")
        names = raw.get("limit_signals")
        if names is None:
            for n, spec in instances.items():
                if spec is None:
                    continue
                for v in spec.fmu.fields.get("limit_violation", []):
                    if v.causality == "output":
                        out.append((n, v))
            return out
        if not isinstance(names, list):
            self.err("events.limit_signals", "must be a list of INSTANCE.OUTPUT")
            return out
        for s in names:
            ep = self._endpoint("events.limit_signals", str(s), instances)
            if ep is None:
                continue
            inst, vs = ep
            for v in vs:
                if v.causality != "output":
                    self.err("events.limit_signals", f"{inst}.{v.name} is not an output")
                else:
                    out.append((inst, v))
        return out


def _line_of(text: str, table: str, key: str) -> int | None:
    """The 1-based line where ``key`` is assigned in ``[table]`` of a TOML text (or None).

    Recognises ``[table]`` followed by ``key = ...`` and a dotted ``key`` in a parent table;
    good enough to point a user at the value, not a TOML parser.
    """
    current = ""
    head = re.compile(r"^\s*\[\s*([^\[\]]+?)\s*\]\s*(#.*)?$")
    for i, line in enumerate(text.splitlines(), 1):
        m = head.match(line)
        if m:
            current = m.group(1).replace(" ", "").replace('"', "")
            continue
        lhs, eq, _ = line.partition("=")
        if not eq:
            continue
        name = lhs.strip().replace(" ", "").replace('"', "")
        full = f"{current}.{name}" if current else name
        if full == f"{table}.{key}":
            return i
    return None


def _string_io(iface: FmuInterface) -> list[str]:
    """Names of an FMU's String inputs and outputs (inputs first), in model order."""
    return [v.name for causality in ("input", "output") for v in iface.variables.values()
            if v.causality == causality and v.type == "String"]


def _io_fields(iface: FmuInterface) -> list[str]:
    """Base names of an FMU's numeric inputs and outputs (inputs first), in model order."""
    out: list[str] = []
    for causality in ("input", "output"):
        for v in iface.variables.values():
            if v.causality == causality and v.type in NUMERIC_TYPES:
                key = v.base if v.index is not None and v.base in iface.fields else v.name
                if key not in out:
                    out.append(key)
    return out
