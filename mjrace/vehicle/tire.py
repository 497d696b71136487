"""Pacejka magic formula (paper eq. 2) and the tire curriculum (paper eq. 4).

The curriculum follows DESIGN.md's reading of eq. 4: with ``k = 2^(1 - t_s)``

    D_t = k D_0,   C_t = C_0^(2^(t_s - 1)),   B_t = k B_0 C_0 D_0 / (C_t D_t),

so that the cornering stiffness ``B_t C_t D_t = k B_0 C_0 D_0``. At ``t_s = 1`` the tire is the
real one; at ``t_s = 0`` it is twice as grippy, twice as stiff and close to linear
(``C_t = sqrt(C_0)``), i.e. near-kinematic.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def pacejka(alpha: ArrayLike, B: float, C: float, D: float) -> np.ndarray | float:
    """Lateral force ``D sin(C atan(B alpha))`` (N) at slip angle ``alpha`` (rad).

    Works on Python floats (returns a float, using :mod:`math`) and on arrays (numpy).
    """
    if isinstance(alpha, float | int):
        return D * math.sin(C * math.atan(B * alpha))
    return D * np.sin(C * np.arctan(B * np.asarray(alpha, dtype=float)))


def check_tire_scale(t_s: float) -> float:
    """``t_s`` as a float, or ValueError when it is not a finite number in [0, 1]."""
    t = float(t_s)
    if not (math.isfinite(t) and 0.0 <= t <= 1.0):
        raise ValueError(f"tire scale t_s must be in [0, 1], got {t_s!r}")
    return t


def curriculum_tire(B0: float, C0: float, D0: float, t_s: float) -> tuple[float, float, float]:
    """The curriculum tire ``(B_t, C_t, D_t)`` of eq. 4 at time scale ``t_s`` in [0, 1]."""
    t = check_tire_scale(t_s)
    k = 2.0 ** (1.0 - t)
    D_t = k * D0
    C_t = C0 ** (2.0 ** (t - 1.0))
    B_t = k * B0 * C0 * D0 / (C_t * D_t)
    return B_t, C_t, D_t


def peak_slip(B: float, C: float) -> float:
    """Slip angle (rad) of the force peak, ``tan(pi / (2 C)) / B`` (infinite for C <= 1)."""
    if C <= 1.0:
        return math.inf
    return math.tan(math.pi / (2.0 * C)) / B
