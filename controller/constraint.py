"""The error transformation (8) of the paper and its analytic time derivative (for (12)).

With constant joint limits ``q_lo < q < q_hi`` and a moving reference q_d, the error
``e = q - q_d`` must stay in ``(e_lo, e_hi)`` with ``e_lo = q_lo - q_d < 0 < e_hi = q_hi - q_d``
(7). Equation (8) maps it onto the whole real line::

    sigma = (1 - rho(e)) e_lo e / (e_lo - e) + rho(e) e_hi e / (e_hi - e),
    rho(e) = 0 if e < 0 else 1.

Both branches have the form ``b e / (b - e)`` with ``b`` the active bound: sigma ≈ e near 0
(slope 1 at 0 from both sides), strictly increasing, and unbounded as e approaches a bound.

Time derivative (used by tau_MOD in (12)), with ``db/dt = -dq_d`` because the joint limits are
constant::

    d sigma/dt = (b^2 de/dt - e^2 db/dt) / (b - e)^2 = (b^2 de/dt + e^2 dq_d) / (b - e)^2.
"""

from __future__ import annotations

import math


def transform(e: float, e_lo: float, e_hi: float) -> float:
    """sigma of (8) for one joint; ``inf``/``-inf`` at or beyond the bounds.

    Parameters
    ----------
    e
        Tracking error q - q_d (rad).
    e_lo, e_hi
        Error bounds of (7), ``e_lo < 0 < e_hi`` (rad).
    """
    b = e_lo if e < 0.0 else e_hi
    if (e <= e_lo) or (e >= e_hi):
        return -math.inf if e < 0.0 else math.inf
    return b * e / (b - e)


def transform_rate(e: float, de: float, e_lo: float, e_hi: float, dqd: float) -> float:
    """Analytic time derivative of sigma (8) for one joint, with moving bounds.

    Parameters
    ----------
    e, de
        Tracking error (rad) and its rate (rad/s).
    e_lo, e_hi
        Error bounds of (7) (rad).
    dqd
        Reference velocity (rad/s); the bounds move with ``-dqd``.
    """
    b = e_lo if e < 0.0 else e_hi
    d = b - e
    return (b * b * de + e * e * dqd) / (d * d)


def transform_slope(e: float, e_lo: float, e_hi: float) -> float:
    """Partial derivative d sigma / d e = b^2 / (b - e)^2 (> 0: (8) is monotone)."""
    b = e_lo if e < 0.0 else e_hi
    d = b - e
    return b * b / (d * d)
