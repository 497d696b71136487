"""Any agent behind the CBF shield: :class:`ShieldedAgent` filters its commands every step.

The environments shield the learner inside :class:`~mjrace.task.core.RaceCore`; this wrapper is
for racing a classical or learned agent with the shield outside an environment.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mjrace.control.agent import AgentContext, AgentObservation, clip_action
from mjrace.control.cbf import CBFConfig, CBFShield
from mjrace.errors import ConfigError


class ShieldedAgent:
    """Any agent with its commands passed through a :class:`CBFShield`.

    Args:
        agent: the wrapped agent.
        shield: a ready shield, or a :class:`CBFConfig` (or ``None`` for defaults) from which a
            shield is built at :meth:`reset` for the context's track and car.
    """

    def __init__(self, agent, shield: CBFShield | CBFConfig | None = None):
        self.agent = agent
        self.name = f"{getattr(agent, 'name', type(agent).__name__)}+cbf"
        if isinstance(shield, CBFShield):
            self.shield: CBFShield | None = shield
            self._config = shield.config
        else:
            self.shield = None
            self._config = shield or CBFConfig()
        self._t_s = shield.t_s if isinstance(shield, CBFShield) else 0.0
        self._tire_t_s: float | None = shield.tire_t_s if isinstance(shield, CBFShield) else None
        self.last_info: dict[str, Any] = {}
        self.last_u_ref: np.ndarray | None = None

    def set_t_s(self, t_s: float, tire_t_s: float | None = None) -> None:
        """Curriculum time scale for the shield (lambda decay and tire model)."""
        self._t_s = float(t_s)
        self._tire_t_s = tire_t_s
        if self.shield is not None:
            self.shield.set_t_s(t_s, tire_t_s)

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        self.agent.reset(context, seed)
        if (
            self.shield is None
            or self.shield.track is not context.track
            or self.shield.car_params is not context.car
        ):
            acc = self.shield.accelerations if self.shield is not None else None
            self.shield = CBFShield(
                context.track,
                context.car,
                self._config,
                accelerations=acc,
                control_dt=float(context.control_dt),
            )
        else:
            self.shield.reset()
        self.shield.set_t_s(self._t_s, self._tire_t_s)

    def act(self, observation: AgentObservation) -> np.ndarray:
        if self.shield is None:
            raise ConfigError("ShieldedAgent.act called before reset")
        u_ref = clip_action(self.agent.act(observation))
        self.last_u_ref = u_ref
        u, info = self.shield.filter(observation.ego, u_ref)
        self.last_info = info
        return u
