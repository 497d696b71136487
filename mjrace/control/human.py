"""A person at the keyboard as an :class:`~mjrace.control.agent.Agent` (``mjrace view``).

MuJoCo's passive viewer reports key *presses* only (its ``key_callback`` gets a key code when a
key goes down, and again for each auto-repeat the desktop sends while it is held; never when it
is released), so the driver's input cannot follow "key held". :class:`KeyboardState` turns the
presses into an action instead:

* **Throttle is latched.** Each press of Up raises it by ``throttle_step`` (to +1); each press of
  Down lowers it by ``throttle_step`` (to -1, full braking). A press against the current sign
  (Down while accelerating, Up while braking) first goes straight to 0, so one press cuts the
  throttle or releases the brake.
* **Steering is an impulse that decays.** Each press of Left (Right) adds ``steer_step`` to the
  left (right) steering, after dropping any steering the other way, and the steering decays
  back to straight with time constant ``steer_return_s``. Holding the key on a desktop with key
  repeat keeps the steering up (the repeats add faster than it decays); without key repeat, tap.

Key codes are GLFW's (the viewer's window library); :data:`KEY_UP` etc. need no GLFW import.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from mjrace.control.agent import AgentContext, AgentObservation
from mjrace.errors import ConfigError

#: GLFW key codes of the arrow keys.
KEY_RIGHT, KEY_LEFT, KEY_DOWN, KEY_UP = 262, 263, 264, 265


@dataclass(frozen=True)
class KeyboardConfig:
    """How key presses become ``[throttle, steering]``.

    Attributes:
        throttle_step: throttle change per press of Up or Down (a fraction of full throttle).
        steer_step: steering added per press of Left or Right (a fraction of ``delta_max``).
        steer_return_s: time constant (s) of the steering's decay back to straight.
    """

    throttle_step: float = 0.25
    steer_step: float = 0.35
    steer_return_s: float = 0.35

    def __post_init__(self) -> None:
        for name in ("throttle_step", "steer_step", "steer_return_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"KeyboardConfig.{name} must be positive, got {v!r}")
        if self.throttle_step > 1 or self.steer_step > 1:
            raise ConfigError("KeyboardConfig.throttle_step and steer_step must be <= 1")


class KeyboardState:
    """The driver's input, fed by key presses (``key_callback``, any thread) and read by
    :class:`HumanAgent` once per control step (:meth:`action`)."""

    def __init__(self, config: KeyboardConfig | None = None) -> None:
        self.config = config or KeyboardConfig()
        self._lock = threading.Lock()
        self.throttle = 0.0
        self.steer = 0.0
        self.presses = 0

    def key_callback(self, key: int) -> None:
        """Take one key press (a GLFW key code); other keys are ignored."""
        cfg = self.config
        with self._lock:
            if key == KEY_UP:
                self.throttle = 0.0 if self.throttle < 0 else min(1.0, self.throttle + cfg.throttle_step)
            elif key == KEY_DOWN:
                self.throttle = 0.0 if self.throttle > 0 else max(-1.0, self.throttle - cfg.throttle_step)
            elif key == KEY_LEFT:
                self.steer = min(1.0, max(self.steer, 0.0) + cfg.steer_step)
            elif key == KEY_RIGHT:
                self.steer = max(-1.0, min(self.steer, 0.0) - cfg.steer_step)
            else:
                return
            self.presses += 1

    def action(self, dt: float) -> np.ndarray:
        """The action ``[throttle, steering]`` now, then let the steering decay for ``dt`` s."""
        with self._lock:
            a = np.array([self.throttle, self.steer])
            self.steer *= math.exp(-dt / self.config.steer_return_s)
            if abs(self.steer) < 1e-3:
                self.steer = 0.0
        return a

    def reset(self) -> None:
        with self._lock:
            self.throttle = self.steer = 0.0
            self.presses = 0


class HumanAgent:
    """Drives with the keyboard: every control step it takes :meth:`KeyboardState.action`."""

    name = "human"

    def __init__(self, keyboard: KeyboardState | None = None) -> None:
        self.keyboard = keyboard or KeyboardState()
        self.dt = 0.02

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        self.dt = context.control_dt
        self.keyboard.reset()

    def act(self, observation: AgentObservation) -> np.ndarray:
        return self.keyboard.action(self.dt)
