"""Getting unstuck: a reverse manoeuvre for classical controllers after a crash.

A tracking controller that ends up across the track after a collision (against a wall, or
turned by the other car) keeps pushing forward and never gets free. :class:`Recovery` watches
the car's speed and heading error; when the car has been nearly still for ``stuck_time_s`` (after
the standing start) it reverses for ``reverse_time_s`` with the steering that turns the car back
towards the driving direction (reversing flips the sign of the yaw rate the steering gives).

A car that is stuck again after a reverse manoeuvre without having driven forwards since is
stuck with its rear against something (the wall it reversed into; a policy that itself drives
backwards): reversing again only pushes it there. The next manoeuvre then goes forwards for
``forward_time_s``, at the opposite lock (forwards, that lock turns the car the same way), and
the one after that reverses again. Measured with the final policies of three 1.5M-step runs
(results/decline), one lap alone on each test and validation track (21 races): two races that
ended ``stuck`` (the ``ours`` run on val-0, three reverse manoeuvres; the ``target_kl`` run on
test-0, five) finish with it; the other 19 are unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mjrace.errors import ConfigError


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
        forward_after_reverse: stuck again after a reverse manoeuvre without having driven
            forwards since: go forwards instead (``False``: always reverse).
        forward_time_s: duration of the forward manoeuvre.
        forward_throttle: throttle of the forward manoeuvre.
    """

    enabled: bool = True
    stuck_speed_mps: float = 0.8
    stuck_time_s: float = 0.6
    grace_s: float = 1.5
    reverse_time_s: float = 0.9
    reverse_throttle: float = -0.7
    forward_after_reverse: bool = True
    forward_time_s: float = 0.9
    forward_throttle: float = 0.6

    def __post_init__(self) -> None:
        for name in ("stuck_time_s", "reverse_time_s", "forward_time_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"RecoveryConfig.{name} must be > 0, got {getattr(self, name)}")
        if not -1.0 <= self.reverse_throttle < 0:
            raise ConfigError(f"RecoveryConfig.reverse_throttle must be in [-1, 0), got {self.reverse_throttle}")
        if not 0 < self.forward_throttle <= 1.0:
            raise ConfigError(f"RecoveryConfig.forward_throttle must be in (0, 1], got {self.forward_throttle}")


class Recovery:
    """State machine: ``action(time, vx, heading_error)`` gives the manoeuvre's action or ``None``."""

    def __init__(self, config: RecoveryConfig | None = None) -> None:
        self.config = config or RecoveryConfig()
        self.reset()

    def reset(self) -> None:
        self._still_since: float | None = None
        self._until = -math.inf
        self._forward = False  # the current (or last) manoeuvre goes forwards
        self._drove_forward = True  # the car drove forwards since the last reverse manoeuvre
        self.count = 0

    def _act(self, heading_error: float) -> tuple[float, float]:
        cfg = self.config
        lock = 1.0 if heading_error > 0 else -1.0
        if self._forward:
            return cfg.forward_throttle, -lock
        return cfg.reverse_throttle, lock

    def action(self, time: float, vx: float, heading_error: float) -> tuple[float, float] | None:
        """``(throttle, steering)`` to get free, or ``None`` to let the controller drive.

        ``heading_error`` is the car's yaw minus the track heading (radians, wrapped).
        """
        cfg = self.config
        if not cfg.enabled:
            return None
        if time < self._until:
            return self._act(heading_error)
        if vx > cfg.stuck_speed_mps:
            self._drove_forward = True
        if time < cfg.grace_s or abs(vx) > cfg.stuck_speed_mps:  # moving either way: not stuck
            self._still_since = None
            return None
        if self._still_since is None:
            self._still_since = time
            return None
        if time - self._still_since >= cfg.stuck_time_s:
            self._forward = cfg.forward_after_reverse and not self._forward and not self._drove_forward
            self._until = time + (cfg.forward_time_s if self._forward else cfg.reverse_time_s)
            if not self._forward:
                self._drove_forward = False
            self._still_since = None
            self.count += 1
            return self._act(heading_error)
        return None
