"""The settings of the communication-step study (its rows) and its steps: defined here only.

A row is a label, the controller of the paper's scenarios it runs
(``scenarios/case<N>_<controller>.toml``) and the FMU parameters it sets on the scenario's
controller instance. The shipped rows set none: their runs at the scenarios' own step are the
main runs of ``robocosim reproduce``. The option rows take their parameters from the presets of
:mod:`controller.params` (the fields in which a preset differs from the defaults, which are the
FMUs' start values), so that a change of a preset changes its row and nothing here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from controller.params import LndParams, NdlcParams, changed_fields

#: Communication steps (s) of the study, for every row.
DEFAULT_STABILITY_STEPS = (1e-4, 2e-4, 3e-4, 5e-4, 1e-3, 2e-3, 5e-3)


def format_value(value: Any) -> str:
    """A parameter value as a row's label shows it: ``2``, ``"interpolated"``, ``[1, 2, 3]``."""
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def describe_params(params: tuple[tuple[str, Any], ...]) -> str:
    """``torque_lowpass = 2, adaptation_update = "interpolated"``, or ``FMU defaults``."""
    if not params:
        return "FMU defaults"
    return ", ".join(f"{name} = {format_value(v)}" for name, v in params)


@dataclass(frozen=True)
class StabilityRow:
    """One setting of the step study.

    Attributes
    ----------
    label
        What the tables, the figure and the progress display call it (``"NDLC slow-sampling"``).
    controller
        The scenarios' controller: ``"pid"``, ``"lnd"`` or ``"ndlc"``.
    params
        ``(name, value)`` of the controller FMU's parameters that the row sets; ``()``: the
        FMU's defaults (the shipped controller).
    """

    label: str
    controller: str
    params: tuple[tuple[str, Any], ...] = ()

    @property
    def shipped(self) -> bool:
        """Whether the row runs the controller as shipped (no parameter set)."""
        return not self.params

    def overrides(self, instance: str) -> dict[str, Any]:
        """The row's parameters as scenario overrides of ``instance`` (``{"ctrl.x": v}``)."""
        return {f"{instance}.{name}": value for name, value in self.params}

    def describe(self) -> str:
        """The parameters it sets, ``torque_lowpass = 2``, or ``FMU defaults``."""
        return describe_params(self.params)


def _option_row(controller: str, params: dict[str, Any], name: str | None = None) -> StabilityRow:
    """A row of a preset: named ``name``, or after the parameters when it sets a few."""
    items = tuple(params.items())
    label = (f"{controller.upper()} {name}" if name
             else f"{controller.upper()}, {describe_params(items)}")  # fmt: skip
    return StabilityRow(label=label, controller=controller, params=items)


def stability_rows() -> tuple[StabilityRow, ...]:
    """The rows of the study, in the order of its tables: each runs both paper cases.

    Built at each call from the presets, so that what the study runs is what the presets say.
    """
    return (
        StabilityRow("PID", "pid"),
        StabilityRow("LND", "lnd"),
        _option_row("lnd", changed_fields(LndParams.slow_sampling())),
        StabilityRow("NDLC", "ndlc"),
        _option_row("ndlc", changed_fields(NdlcParams.slow_sampling()), "slow-sampling"),
    )
