"""The settings of the CBF shield (:class:`CBFConfig`), apart from the shield so that the
environment configuration can hold them without loading the solver.

See :mod:`mjrace.control.cbf` for what each setting does in the barrier condition and the QP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mjrace.errors import ConfigError


@dataclass(frozen=True)
class CBFConfig:
    """Parameters of the CBF shield.

    Attributes:
        lambda1_0: first time constant of the second-order barrier at ``t_s = 0``, seconds. Larger
            values make the shield act earlier (further from the wall).
        lambda2_0: second time constant at ``t_s = 0``, seconds.
        K_viol: weight of the squared constraint violation (slack) in the QP; "very high" so that
            the constraint is met whenever the actuator box allows it.
        margin: extra clearance between the chassis footprint and the wall, metres.
        weight_throttle: weight of ``(d - d_ref)^2`` in the interference norm.
        weight_steering: weight of ``(s - s_ref)^2`` (normalised steering) in the norm.
        footprint: ``"corners"`` uses the chassis corners (heading dependent, exact for a box);
            ``"half_width"`` uses the car's half width only (ignores the heading).
        scan_points: steering values (evenly spaced over ``[-1, 1]``) scanned to pick the
            linearisation point when ``u_ref`` is unsafe.
        hold_time: time the command is held (the control period), seconds; the condition is
            also enforced at the state predicted after it. ``None`` uses the shield's
            ``control_dt``; 0 disables the prediction (pure continuous-time condition).
        sqp_iterations: maximum linearise-and-solve rounds per call (1 = linearise at ``u_ref``).
        sqp_tol: stop re-linearising when the command moved less than this (normalised units).
        fd_step: finite-difference step of the linearisation, in normalised command units,
            for the methods that linearise by finite differences: a user-supplied acceleration
            model and ``CBFShield(reference=True)``. The built-in eq. 2 model is linearised
            analytically and does not use it.
        activation_tol: ``u_ref`` passes untouched when ``psi(u_ref) >= -activation_tol`` for both
            walls (no QP is solved), metres.
        eps_abs: OSQP absolute tolerance.
        eps_rel: OSQP relative tolerance.
        max_iter: OSQP iteration limit per solve.
        polishing: OSQP solution polishing (more exact active set, slower).
    """

    lambda1_0: float = 0.25
    lambda2_0: float = 0.25
    K_viol: float = 1.0e5
    margin: float = 0.15
    weight_throttle: float = 1.0
    weight_steering: float = 1.0
    footprint: str = "corners"
    scan_points: int = 7
    hold_time: float | None = None
    sqp_iterations: int = 2
    sqp_tol: float = 1e-3
    fd_step: float = 1e-3
    activation_tol: float = 0.0
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    max_iter: int = 60
    polishing: bool = False

    def __post_init__(self) -> None:
        for name in ("lambda1_0", "lambda2_0", "margin"):
            if not math.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ConfigError(
                    f"CBFConfig.{name} must be finite and >= 0, got {getattr(self, name)}"
                )
        for name in ("K_viol", "weight_throttle", "weight_steering", "fd_step", "eps_abs"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"CBFConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.footprint not in ("corners", "half_width"):
            raise ConfigError(
                f"CBFConfig.footprint must be 'corners' or 'half_width', got {self.footprint!r}"
            )
        if self.scan_points < 2:
            raise ConfigError(f"CBFConfig.scan_points must be >= 2, got {self.scan_points}")
        if self.sqp_iterations < 1:
            raise ConfigError(f"CBFConfig.sqp_iterations must be >= 1, got {self.sqp_iterations}")
