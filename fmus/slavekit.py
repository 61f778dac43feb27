"""Shared machinery of the robocosim pythonfmu slaves: vector ports, parameters, checks, state.

Every FMU of this package is a thin :class:`RobocosimSlave` subclass that declares its ports and
parameters here and calls into :mod:`plant` / :mod:`controller`. This module is shipped inside
each FMU (``resources/fmus/slavekit.py``), so it imports nothing from the rest of :mod:`fmus`.

Conventions (DESIGN §4):

- A vector signal ``q`` is three FMI scalars ``q[1]``, ``q[2]``, ``q[3]`` (structured naming).
- Parameters come from the fields of the math's frozen dataclasses: a 3-tuple field ``k0``
  becomes ``k0[1..3]``; ``unit`` and ``description`` come from the field metadata and the
  default is the start value. A field added to a dataclass appears in the FMU by itself.
- Outputs are computed lazily by the subclass' :meth:`RobocosimSlave._compute_outputs` and
  cached until an input or parameter changes or a step is done, so a controller's torque is a
  direct feedthrough of the inputs set at the current communication point.
- Errors never raise into pythonfmu (a Python exception there becomes fmi2Fatal and destroys the
  instance). A rejected value or a failed call is logged with status ``error`` and the FMU's
  loader (``fmus/native/pythonfmu_shim.c``) turns that into an fmi2Error return.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Callable
from typing import Any
from xml.etree.ElementTree import Element

from pythonfmu.enums import Fmi2Causality, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, ScalarVariable, String

Vec3 = tuple[float, float, float]
JOINTS = (1, 2, 3)


def vector_names(name: str) -> list[str]:
    """The structured FMI names ``name[1]``, ``name[2]``, ``name[3]`` of a 3-vector."""
    return [f"{name}[{i}]" for i in JOINTS]


def _with_unit(element: Element, type_tag: str, unit: str | None) -> Element:
    if unit:
        node = element.find(type_tag)
        if node is not None:
            node.set("unit", unit)
    return element


class UnitReal(Real):
    """A pythonfmu Real that also writes its unit and an exactly round-tripping start value.

    pythonfmu 0.7.0 has no unit attribute and writes start with 16 significant digits, which
    does not round-trip every double (e.g. pi/2); ``repr`` does.
    """

    def __init__(self, name: str, unit: str | None = None, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self.unit = unit

    def to_xml(self) -> Element:
        element = ScalarVariable.to_xml(self)
        attrib = {}
        if self.unit:
            attrib["unit"] = self.unit
        if self.start is not None:
            attrib["start"] = repr(float(self.start))
        element.append(Element("Real", attrib))
        return element


def _guarded(default: Any = None) -> Callable:
    """Turn any exception of an FMI hook into an error log (fmi2Error), never fmi2Fatal."""

    def decorate(method: Callable) -> Callable:
        @functools.wraps(method)
        def wrapper(self: RobocosimSlave, *args: Any, **kwargs: Any) -> Any:
            try:
                return method(self, *args, **kwargs)
            except Exception as exc:
                self.log_error(f"{method.__name__}: {type(exc).__name__}: {exc}")
                return default

        return wrapper

    return decorate


class RobocosimSlave(Fmi2Slave):
    """Base class of the five FMUs (see the module docstring for the conventions).

    Subclasses declare ports and parameters in ``__init__`` (after calling this one) and
    implement :meth:`_build_model`, :meth:`_compute_outputs` and :meth:`_step`, and
    :meth:`_model_state` / :meth:`_restore_model_state` for fmi2Get/SetFMUstate.
    """

    #: Whether doStep must evaluate the outputs at t_k first (controllers: advance() uses the
    #: intermediates of the last compute()).
    compute_before_step = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: dict[str, Any] = {}  # parameters and inputs, by FMI name
        self._kinds: dict[str, str] = {}  # name -> "parameter" | "input"
        self._choices: dict[str, tuple[str, ...]] = {}
        self._outputs: dict[str, Any] | None = None  # cache of _compute_outputs()
        self._model: Any = None
        self._model_dirty = True  # a parameter changed since the model was built
        self._initialized = False  # exitInitializationMode done
        self._failed = False  # the model could not be built from the parameters
        self.time = 0.0
        # Fast paths of fmi2GetReal/fmi2SetReal (see get_real/set_real): value reference ->
        # (output name, index) and value reference -> input name.
        self._real_outputs: dict[int, tuple[str, int]] = {}
        self._real_inputs: dict[int, str] = {}

    # ---- declaration helpers ------------------------------------------------------------
    def add_vector_input(self, name: str, unit: str, description: str, start: Vec3 = (0, 0, 0)):
        """Declare inputs ``name[1..3]`` (continuous Real)."""
        for i, full in enumerate(vector_names(name)):
            self._add_value(full, float(start[i]), "input")
            var = UnitReal(
                full,
                unit=unit or None,
                causality=Fmi2Causality.input,
                variability=Fmi2Variability.continuous,
                description=f"{description} (joint {i + 1})",
                getter=functools.partial(self._values.__getitem__, full),
                setter=functools.partial(self._set_value, full),
            )
            self.register_variable(var)
            self._real_inputs[var.value_reference] = full

    def add_vector_output(self, name: str, unit: str, description: str, kind: type = float) -> None:
        """Declare outputs ``name[1..3]``, read from ``_compute_outputs()[name]``.

        ``kind=bool`` declares discrete Boolean outputs; ``float`` continuous Reals.
        """
        for i, full in enumerate(vector_names(name)):
            getter = functools.partial(self._output_value, name, i)
            if kind is bool:
                var: ScalarVariable = Boolean(
                    full,
                    causality=Fmi2Causality.output,
                    variability=Fmi2Variability.discrete,
                    description=f"{description} (joint {i + 1})",
                    getter=getter,
                )
            else:
                var = UnitReal(
                    full,
                    unit=unit or None,
                    causality=Fmi2Causality.output,
                    variability=Fmi2Variability.continuous,
                    description=f"{description} (joint {i + 1})",
                    getter=getter,
                )
            self.register_variable(var)
            if kind is not bool:
                self._real_outputs[var.value_reference] = (name, i)

    def add_parameter(
        self,
        name: str,
        default: Any,
        unit: str,
        description: str,
        choices: tuple[str, ...] | None = None,
    ) -> None:
        """Declare one fixed parameter; its FMI type follows the Python type of ``default``."""
        self._add_value(name, default, "parameter")
        common: dict[str, Any] = dict(
            causality=Fmi2Causality.parameter,
            variability=Fmi2Variability.fixed,
            description=description,
            getter=functools.partial(self._values.__getitem__, name),
            setter=functools.partial(self._set_value, name),
        )
        if isinstance(default, bool):
            self.register_variable(Boolean(name, **common))
        elif isinstance(default, int):
            self.register_variable(Integer(name, **common))
        elif isinstance(default, str):
            if choices:
                self._choices[name] = tuple(choices)
                common["description"] = f"{description} [choices: {', '.join(choices)}]"
            self.register_variable(String(name, **common))
        else:
            self.register_variable(UnitReal(name, unit=unit or None, **common))

    def add_dataclass_parameters(self, cls: type, prefix: str = "") -> None:
        """Declare one parameter per field of the frozen dataclass ``cls`` (see module doc)."""
        for f in dataclasses.fields(cls):
            meta = f.metadata
            default = f.default
            if default is dataclasses.MISSING and f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            unit = meta.get("unit", "")
            description = meta.get("description", f.name)
            name = prefix + f.name
            if isinstance(default, tuple):
                for i, full in enumerate(vector_names(name)):
                    self.add_parameter(
                        full, float(default[i]), unit, f"{description} (joint {i + 1})"
                    )
            else:
                if isinstance(default, float):
                    default = float(default)
                self.add_parameter(name, default, unit, description, meta.get("choices"))

    def dataclass_from_parameters(self, cls: type, prefix: str = "") -> Any:
        """Build ``cls`` from the current parameter values (the inverse of the above)."""
        kwargs: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            name = prefix + f.name
            if name in self._values:
                kwargs[f.name] = self._values[name]
            else:
                kwargs[f.name] = tuple(self._values[n] for n in vector_names(name))
        return cls(**kwargs)

    def vector(self, name: str) -> Vec3:
        """Current value of the input or parameter vector ``name[1..3]``."""
        v = self._values
        return (v[f"{name}[1]"], v[f"{name}[2]"], v[f"{name}[3]"])

    # ---- values -------------------------------------------------------------------------
    def _add_value(self, name: str, value: Any, kind: str) -> None:
        self._values[name] = value
        self._kinds[name] = kind

    def log_error(self, message: str) -> None:
        """Log ``message`` with status error: the FMI call then returns fmi2Error."""
        self.log(message, Fmi2Status.error)

    def _set_value(self, name: str, value: Any) -> None:
        kind = self._kinds[name]
        if kind == "parameter" and self._initialized:
            self.log_error(f"parameter '{name}' is fixed: set it before fmi2ExitInitializationMode")
            return
        if isinstance(value, float) and not math.isfinite(value):
            self.log_error(f"non-finite value {value!r} for {kind} '{name}' rejected")
            return
        if name in self._choices and value not in self._choices[name]:
            self.log_error(
                f"value {value!r} for parameter '{name}' rejected: expected one of "
                f"{', '.join(self._choices[name])}"
            )
            return
        if self._values[name] != value:
            self._values[name] = value
            self._outputs = None
            if kind == "parameter":
                self._model_dirty = True

    def _output_value(self, name: str, index: int) -> Any:
        outputs = self._current_outputs()
        if outputs is None:
            return math.nan
        try:
            return outputs[name][index]
        except (KeyError, IndexError):
            self.log_error(f"output '{name}[{index + 1}]' is not computed by the model")
            return math.nan

    def _current_outputs(self) -> dict[str, Any] | None:
        if self._outputs is None:
            if not self._ensure_model():
                return None
            try:
                outputs = self._compute_outputs()
            except Exception as exc:
                self.log_error(f"computing the outputs failed: {type(exc).__name__}: {exc}")
                return None
            for name, values in outputs.items():
                # a sum of finite floats is finite unless it overflows: check each value only
                # when the cheap test fails
                if math.isfinite(sum(values)):
                    continue
                for i, value in enumerate(values):
                    if isinstance(value, float) and not math.isfinite(value):
                        self.log_error(
                            f"output '{name}[{i + 1}]' is non-finite ({value!r}) at t={self.time}"
                        )
            self._outputs = outputs
        return self._outputs

    def _ensure_model(self) -> bool:
        """(Re)build the model from the parameters while they may still change."""
        if self._model is None or (self._model_dirty and not self._initialized):
            try:
                self._model = self._build_model()
                self._failed = False
            except Exception as exc:
                self._model = None
                self._failed = True
                self.log_error(f"invalid parameters: {type(exc).__name__}: {exc}")
                return False
            self._model_dirty = False
            self._outputs = None
        return True

    # ---- batched value access -------------------------------------------------------------
    # pythonfmu's get_real/set_real call one getter/setter per value reference with type
    # checks; the master moves 15-20 values per FMU per step, so these paths dominated the
    # co-simulation's cost. Same semantics: outputs from one computation of the model at the
    # current inputs, inputs checked for finiteness; anything else goes the generic way.
    def get_real(self, vrs: list[int]) -> list[float]:
        """fmi2GetReal: outputs from the cached computation, other variables as pythonfmu."""
        out_map = self._real_outputs
        outputs: dict[str, Any] | None = None
        values: list[float] = []
        for vr in vrs:
            where = out_map.get(vr)
            if where is None:
                values.extend(super().get_real([vr]))
                continue
            if outputs is None:
                outputs = self._current_outputs()
                if outputs is None:
                    outputs = {}
            vec = outputs.get(where[0])
            values.append(float(vec[where[1]]) if vec is not None else math.nan)
        return values

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        """fmi2SetReal: inputs directly (non-finite values refused), others as pythonfmu."""
        in_map = self._real_inputs
        store = self._values
        isfinite = math.isfinite
        for vr, value in zip(vrs, values, strict=True):
            name = in_map.get(vr)
            if name is None:
                super().set_real([vr], [value])
            elif not isfinite(value):
                self.log_error(f"non-finite value {value!r} for input '{name}' rejected")
            elif store[name] != value:
                store[name] = value
                self._outputs = None

    # ---- FMI hooks ------------------------------------------------------------------------
    @_guarded()
    def setup_experiment(
        self, start_time: float, stop_time: float | None = None, tolerance: float | None = None
    ) -> None:
        """Record the start time (the model's clock for time-dependent outputs)."""
        self.time = float(start_time)
        self._outputs = None

    @_guarded()
    def exit_initialization_mode(self) -> None:
        """Build the model from the parameters and compute the outputs at t0 (DESIGN §3)."""
        self._model_dirty = True
        self._model = None
        if self._ensure_model():
            self._initialized = True
            self._current_outputs()

    @_guarded(default=False)
    def do_step(self, current_time: float, step_size: float) -> bool:
        """Advance the model over [t, t+h] with the inputs held; False (refused) on failure."""
        if not self._initialized or self._model is None:
            self.log_error("doStep before a successful fmi2ExitInitializationMode")
            return False
        if not (math.isfinite(step_size) and step_size > 0):
            self.log_error(f"communication step size {step_size!r} must be positive and finite")
            return False
        # The step uses the inputs current at t_k; a controller's compute() must have seen
        # them (its advance() integrates from the last compute()).
        if self.compute_before_step and self._current_outputs() is None:
            return False
        self._step(current_time, step_size)
        self.time = current_time + step_size
        self._outputs = None
        return True

    # ---- FMU state ------------------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        """The whole state: values, clock, flags and the model's own state (a deep copy)."""
        return {
            "values": dict(self._values),
            "time": self.time,
            "initialized": self._initialized,
            "model": None if self._model is None else copy.deepcopy(self._model_state()),
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        try:
            params_changed = any(
                self._values[name] != value
                for name, value in state["values"].items()
                if self._kinds[name] == "parameter"
            )
            self._values.update(state["values"])
            self.time = state["time"]
            if state["model"] is not None:
                if self._model is None or params_changed:
                    self._model_dirty = True
                    self._initialized = False
                    if not self._ensure_model():
                        return
                self._restore_model_state(copy.deepcopy(state["model"]))
            self._initialized = state["initialized"]
            self._outputs = None
        except Exception as exc:
            self.log_error(f"fmi2SetFMUstate failed: {type(exc).__name__}: {exc}")

    # ---- to be provided by subclasses ------------------------------------------------------
    def _build_model(self) -> Any:
        raise NotImplementedError

    def _compute_outputs(self) -> dict[str, Any]:
        raise NotImplementedError

    def _step(self, current_time: float, step_size: float) -> None:
        raise NotImplementedError

    def _model_state(self) -> Any:
        return self._model.get_state()

    def _restore_model_state(self, state: Any) -> None:
        self._model.set_state(state)


# ---- controllers -------------------------------------------------------------------------
REFERENCE_INPUTS: tuple[tuple[str, str, str], ...] = (
    ("q", "rad", "Measured joint position"),
    ("dq", "rad/s", "Measured joint velocity"),
    ("qd", "rad", "Desired joint position"),
    ("dqd", "rad/s", "Desired joint velocity"),
    ("ddqd", "rad/s2", "Desired joint acceleration"),
)


class ControllerSlave(RobocosimSlave):
    """A sampled controller of :mod:`controller` as an FMU.

    ``tau`` and the diagnostics are direct feedthrough: reading them after setting the inputs
    at t_k returns ``compute()`` of those inputs; ``doStep(t_k, h)`` then calls ``advance(h)``,
    which integrates the controller's states over [t_k, t_k+h] with those same inputs.

    Subclasses set :attr:`params_cls`, :attr:`controller_cls` and :attr:`DIAGNOSTICS`
    (name, unit, description) for the entries of ``diagnostics()`` exposed as outputs.
    """

    params_cls: type
    controller_cls: type
    DIAGNOSTICS: tuple[tuple[str, str, str], ...] = ()
    compute_before_step = True

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        for name, unit, description in REFERENCE_INPUTS:
            self.add_vector_input(name, unit, description)
        self.add_vector_output("tau", "N.m", "Control torque held over [t_k, t_k+h]")
        for name, unit, description in self.DIAGNOSTICS:
            self.add_vector_output(name, unit, description)
        self.add_dataclass_parameters(self.params_cls)

    @classmethod
    def feedthrough(cls) -> dict[str, tuple[str, ...]]:
        """Output vector -> input vectors it depends on (for ModelStructure/Outputs)."""
        inputs = tuple(name for name, _, _ in REFERENCE_INPUTS)
        return {name: inputs for name in ("tau", *(d[0] for d in cls.DIAGNOSTICS))}

    def _build_model(self) -> Any:
        return self.controller_cls(self.dataclass_from_parameters(self.params_cls))

    def _compute_outputs(self) -> dict[str, Any]:
        tau = self._model.compute(*(self.vector(name) for name, _, _ in REFERENCE_INPUTS))
        outputs: dict[str, Any] = {"tau": tuple(tau)}
        diagnostics = self._model.diagnostics()
        for name, _, _ in self.DIAGNOSTICS:
            if name in diagnostics:
                outputs[name] = tuple(float(x) for x in diagnostics[name])
        return outputs

    def _step(self, current_time: float, step_size: float) -> None:
        self._model.advance(step_size)
