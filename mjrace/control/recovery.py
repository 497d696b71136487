"""Getting unstuck: a reverse manoeuvre for classical controllers after a crash.

A tracking controller that ends up across the track after a collision (against a wall, or
turned by the other car) keeps pushing forward and never gets free. :class:`Recovery` watches
the car's speed and heading error; when the car has been nearly still for ``stuck_time_s`` (after
the standing start) it reverses for ``reverse_time_s`` with the steering that turns the car back
towards the driving direction (reversing flips the sign of the yaw rate the steering gives).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class RecoveryConfig:
    """When and how to back out.

    Attributes:
        enabled: use the manoeuvre at all.
        stuck_speed_mps: below this speed (forwards or backwards) the car counts as not moving.
        stuck_time_s: ... for this long (once ``grace_s`` of race time has passed) triggers it.
        grace_s: no recovery in the first seconds (standing start).
        reverse_time_s: duration of the reverse manoeuvre.
        reverse_throttle: throttle while reversing (negative: the drivetrain pulls backwards).
    """

    enabled: bool = True
    stuck_speed_mps: float = 0.8
    stuck_time_s: float = 0.6
    grace_s: float = 1.5
    reverse_time_s: float = 0.9
    reverse_throttle: float = -0.7


class Recovery:
    """State machine: ``action(time, vx, heading_error)`` gives the reverse action or ``None``."""

    def __init__(self, config: RecoveryConfig | None = None) -> None:
        self.config = config or RecoveryConfig()
        self.reset()

    def reset(self) -> None:
        self._still_since: float | None = None
        self._reverse_until = -math.inf
        self.count = 0

    def action(self, time: float, vx: float, heading_error: float) -> tuple[float, float] | None:
        """``(throttle, steering)`` to back out, or ``None`` to let the controller drive.

        ``heading_error`` is the car's yaw minus the track heading (radians, wrapped).
        """
        cfg = self.config
        if not cfg.enabled:
            return None
        if time < self._reverse_until:
            steer = 1.0 if heading_error > 0 else -1.0
            return cfg.reverse_throttle, steer
        if time < cfg.grace_s or abs(vx) > cfg.stuck_speed_mps:  # moving either way: not stuck
            self._still_since = None
            return None
        if self._still_since is None:
            self._still_since = time
            return None
        if time - self._still_since >= cfg.stuck_time_s:
            self._reverse_until = time + cfg.reverse_time_s
            self._still_since = None
            self.count += 1
            steer = 1.0 if heading_error > 0 else -1.0
            return cfg.reverse_throttle, steer
        return None
