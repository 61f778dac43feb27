"""Table 2 of the paper: the controllers' parameters, with units and descriptions.

Readings (docs/design.md §4): "I_4" in Table 2 is I_3; the nominal inertia Mbar = I; LND's
"K_c3 = 30" is the gain of its disturbance observer (k_c2 in (C.4)). Each dataclass field carries
``unit`` and ``description`` metadata, which the FMU builder turns into FMU parameters
(a 3-tuple ``k0`` becomes ``k0[1]``, ``k0[2]``, ``k0[3]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from plant.params import param

Vec3 = tuple[float, float, float]

_HALF_PI = math.pi / 2

LEAKAGE_MODES = ("explicit", "implicit")
ADAPTATION_UPDATES = ("held", "interpolated")


def _check_finite(obj: object) -> None:
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, (int, float)) and not math.isfinite(v):
                raise ValueError(f"{type(obj).__name__}.{f.name}={value!r}: must be finite")
        if isinstance(value, tuple) and len(value) != 3:
            raise ValueError(f"{type(obj).__name__}.{f.name}={value!r}: expected 3 values")


def changed_fields(preset: object, base: object | None = None) -> dict[str, object]:
    """The fields in which ``preset`` differs from ``base``, as FMU parameter values.

    Parameters
    ----------
    preset
        A parameter dataclass instance (e.g. ``NdlcParams.slow_sampling()``).
    base
        What it is compared with; default: its class's defaults (the FMU's start values).

    Returns
    -------
    dict
        ``{field: value}`` in field order; a 3-tuple becomes a list (one FMU vector parameter).
    """
    ref = type(preset)() if base is None else base
    out: dict[str, object] = {}
    for f in dataclasses.fields(preset):  # type: ignore[arg-type]
        value = getattr(preset, f.name)
        if value != getattr(ref, f.name):
            out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


@dataclass(frozen=True)
class PidParams:
    """PID of Table 2: ``tau = -(Kp e + Ki int(e) dt + Kd de/dt)``, e = q - q_d."""

    kp: Vec3 = param((700.0, 900.0, 500.0), "N.m/rad", "Proportional gains K_P (Table 2)")
    ki: Vec3 = param((50.0, 10.0, 10.0), "N.m/(rad.s)", "Integral gains K_I (Table 2)")
    kd: Vec3 = param((10.0, 10.0, 10.0), "N.m.s/rad", "Derivative gains K_D (Table 2)")

    def __post_init__(self) -> None:
        _check_finite(self)


@dataclass(frozen=True)
class LndParams:
    """LND backstepping controller of Appendix C with Table 2's gains.

    The network's inputs and centres are not given by the paper: we use one network per joint
    over ``(q_i, dq_i, dr_i)`` (dr the virtual acceleration) on a grid of ``rbf_centres`` per
    input.
    """

    mbar: Vec3 = param((1.0, 1.0, 1.0), "kg.m2", "Nominal inertia Mbar (diagonal; Table 2: I)")
    kc0: Vec3 = param((10.0, 100.0, 10.0), "1/s", "Virtual-control gains K_c0 of (C.1)")
    kc1: Vec3 = param((200.0, 100.0, 10.0), "1/s", "Control gains K_c1 of (C.2)")
    kc2: Vec3 = param(
        (30.0, 30.0, 30.0), "1/s", "Disturbance-observer gains of (C.4) (Table 2's K_c3)"
    )
    gamma: Vec3 = param((500.0, 500.0, 500.0), "", "Learning rates Gamma of (C.3)")
    mu: Vec3 = param((0.002, 0.002, 0.002), "", "Leakage rates mu of (C.3)")
    rbf_centres: int = param(5, "", "Gaussian centres per network input (grid)")
    rbf_q_range: float = param(_HALF_PI, "rad", "Centres of q span [-range, range]")
    rbf_dq_range: float = param(2 * math.pi, "rad/s", "Centres of dq span [-range, range]")
    rbf_ddq_range: float = param(
        40.0, "rad/s2", "Centres of the virtual acceleration dr span [-range, range]"
    )
    rbf_width_factor: float = param(1.0, "", "Gaussian width as a multiple of the spacing")
    torque_lowpass: float = param(
        0.0,
        "",
        "Discrete low-pass on the applied torque, time constant in samples (T = c h);"
        " 0 = none (paper)",
    )

    @classmethod
    def slow_sampling(cls, **changes: object) -> LndParams:
        """Table 2's gains with the torque low-pass that holds the loop at h = 1 ms.

        ``torque_lowpass = 2`` (samples), the counterpart of :meth:`NdlcParams.slow_sampling`
        (derived in ``results/analysis/ndlc_1khz.md``). ``changes`` override fields as in
        :func:`dataclasses.replace`.
        """
        base = {"torque_lowpass": 2.0}
        return cls(**{**base, **changes})  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        _check_finite(self)
        if self.torque_lowpass < 0.0:
            raise ValueError("LndParams: torque_lowpass must be >= 0")


@dataclass(frozen=True)
class NdlcParams:
    """The paper's controller (NDLC), eqs (5)-(22), with Table 2's gains.

    The RBF network of (5) has one network per joint over ``(q_i, dq_i, tau_c,i)`` with
    ``rbf_centres`` Gaussians per input (paper: 9, so 729 nodes); the centre ranges are not in
    the paper (docs/design.md §4 default: ±pi/2 rad, ±2pi rad/s, ±150 N·m, width = spacing).

    Discretization (see :mod:`controller.ndlc`): the defaults ship a 5 ms low-pass on the
    network's tau_c input (``tau_c_filter``), without which the controller diverges at
    communication steps of 0.1 ms and above; the paper's sgn and explicit Euler are kept.
    ``NdlcParams.paper_literal()`` is the paper-literal setting (``tau_c_filter = 0``).
    """

    mbar: Vec3 = param((1.0, 1.0, 1.0), "kg.m2", "Nominal inertia Mbar (diagonal; Table 2: I)")
    k0: Vec3 = param((100.0, 100.0, 10.0), "1/s", "Sliding-manifold gains K_0 of (9)")
    k1: Vec3 = param((40.0, 100.0, 2.0), "1/s", "Driving gains K_1 of (14)")
    p: Vec3 = param((1.0, 1.0, 1.0), "", "Driving offsets p >= 1 of (14)")
    k2: Vec3 = param((0.1, 0.1, 0.1), "rad/s2", "Robust gains K_2 of (15), (20)")
    k3: Vec3 = param((200.0, 200.0, 200.0), "rad/s3", "Observer robust gains K_3 of (21)")
    eta1: Vec3 = param((10.0, 10.0, 10.0), "1/s", "Leakage rates eta_1 of (17), (22)")
    eta2: Vec3 = param((10.0, 10.0, 10.0), "1/s", "Leakage rates eta_2 of (22)")
    eps: Vec3 = param((200.0, 200.0, 200.0), "", "Excitation rates Xi (epsilon) of (17)-(22)")
    beta: Vec3 = param((10.0, 10.0, 10.0), "", "Excitation rates B (beta) of (21)-(22)")
    alpha: Vec3 = param((2.0, 2.0, 2.0), "1/s", "Disturbance-model rates alpha of (19), (21)")
    q_min: Vec3 = param((-_HALF_PI,) * 3, "rad", "Lower joint limits of (2)")
    q_max: Vec3 = param((_HALF_PI,) * 3, "rad", "Upper joint limits of (2)")
    rbf_centres: int = param(9, "", "Gaussian centres per network input (9^3 = 729 nodes)")
    rbf_q_range: float = param(_HALF_PI, "rad", "Centres of q span [-range, range]")
    rbf_dq_range: float = param(2 * math.pi, "rad/s", "Centres of dq span [-range, range]")
    rbf_tau_range: float = param(150.0, "N.m", "Centres of tau_c span [-range, range]")
    rbf_width_factor: float = param(1.0, "", "Gaussian width as a multiple of the spacing")
    tau_c_filter: float = param(
        0.005,
        "s",
        "Time constant of the low-pass on the tau_c fed to the network of (5); 0 = paper",
    )
    sgn_width: float = param(
        0.0, "rad/s", "Boundary layer of sgn(s) in (20)-(22): tanh(s/width); 0 = paper's sgn"
    )
    leakage: str = param(
        "explicit",
        "",
        "Integration of the leakage terms of (21), (22): explicit Euler (paper) or implicit",
        choices=LEAKAGE_MODES,
    )
    adaptation_update: str = param(
        "held",
        "",
        "Integration of (21), (22) over a sample: s, sgn(s), xi held at t_k (explicit Euler) or"
        " interpolated between t_k and t_k+1 (exact sgn average, applied at t_k+1)",
        choices=ADAPTATION_UPDATES,
    )
    torque_lowpass: float = param(
        0.0,
        "",
        "Discrete low-pass on the applied torque, time constant in samples (T = c h);"
        " 0 = none (paper)",
    )
    relay_layer: float = param(
        0.0,
        "s",
        "Boundary layer of sgn(s) in (20)-(22), tanh(s/w), w = relay_layer h k3 (1 + beta"
        " |xi|^2_max) (the relay terms' change per sample times this time); 0 = paper's sgn",
    )

    @classmethod
    def paper_literal(cls, **changes: object) -> NdlcParams:
        """The paper-literal discretization: raw sgn, tau_c of the last sample, explicit Euler.

        Table 2's gains with ``tau_c_filter = 0``, ``sgn_width = 0``, ``leakage = "explicit"``
        (diverges at communication steps of 0.1 ms and above; see the module docstring of
        :mod:`controller.ndlc`). ``changes`` override fields as in :func:`dataclasses.replace`.
        """
        base = {
            "tau_c_filter": 0.0, "sgn_width": 0.0, "leakage": "explicit",
            "adaptation_update": "held", "torque_lowpass": 0.0, "relay_layer": 0.0,
        }  # fmt: skip
        return cls(**{**base, **changes})  # type: ignore[arg-type]

    @classmethod
    def slow_sampling(cls, **changes: object) -> NdlcParams:
        """The shipped defaults plus the three options that hold the loop at h = 1 and 2 ms.

        ``adaptation_update = "interpolated"``, ``torque_lowpass = 3`` (samples) and
        ``relay_layer = 0.1`` (s); Table 2's gains and the 5 ms tau_c filter unchanged. Derived
        in ``results/analysis/ndlc_1khz.md``: the low-pass is the smallest for which the sampled
        loop, linearized at the start of case 1, is stable at 1 ms; the relay layer is 2.5
        times the smallest for which the sampled loop inside the layer is stable (0.039 s at
        every h from 0.1 to 2 ms). ``changes`` override fields as in
        :func:`dataclasses.replace`.
        """
        base = {"adaptation_update": "interpolated", "torque_lowpass": 3.0, "relay_layer": 0.1}
        return cls(**{**base, **changes})  # type: ignore[arg-type]

    def __post_init__(self) -> None:
        _check_finite(self)
        if self.tau_c_filter < 0.0 or self.sgn_width < 0.0:
            raise ValueError("NdlcParams: tau_c_filter and sgn_width must be >= 0")
        if self.leakage not in LEAKAGE_MODES:
            raise ValueError(f"NdlcParams.leakage={self.leakage!r}: one of {LEAKAGE_MODES}")
        if self.adaptation_update not in ADAPTATION_UPDATES:
            raise ValueError(
                f"NdlcParams.adaptation_update={self.adaptation_update!r}: one of"
                f" {ADAPTATION_UPDATES}"
            )
        if self.torque_lowpass < 0.0 or self.relay_layer < 0.0:
            raise ValueError("NdlcParams: torque_lowpass and relay_layer must be >= 0")
        if self.relay_layer > 0.0 and self.sgn_width > 0.0:
            raise ValueError(
                "NdlcParams: sgn_width and relay_layer both set a boundary layer of sgn(s);"
                " set one of them to 0"
            )
        if any(v < 1.0 for v in self.p):
            raise ValueError(f"NdlcParams.p={self.p!r}: (14) needs p_i >= 1")
        if any(lo >= 0.0 or hi <= 0.0 for lo, hi in zip(self.q_min, self.q_max, strict=True)):
            raise ValueError("NdlcParams: joint limits must satisfy q_min < 0 < q_max")
