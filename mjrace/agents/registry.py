"""The agent registry: every agent by name, classical and learned.

:func:`register_agent` adds a factory under a name; :func:`make_agent` builds one by name, or
the PPO policy of a policy file (``*.zip``). The built-in agents are registered by
:mod:`mjrace.agents.classical` and :mod:`mjrace.agents.policy` when :mod:`mjrace.agents` is
imported; a training run registers the policy it is training (``mjrace.train.callbacks``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from mjrace.agents.policy import PolicyAgent
from mjrace.control.agent import Agent
from mjrace.errors import UnknownNameError

AgentFactory = Callable[..., Agent]
_REGISTRY: dict[str, AgentFactory] = {}
_DESCRIPTIONS: dict[str, str] = {}


def register_agent(name: str, description: str = "") -> Callable[[AgentFactory], AgentFactory]:
    """Decorator registering an agent factory under ``name`` (used by the CLI and the envs)."""

    def deco(factory: AgentFactory) -> AgentFactory:
        _REGISTRY[name] = factory
        doc_lines = (factory.__doc__ or "").strip().splitlines()
        _DESCRIPTIONS[name] = description or (doc_lines[0] if doc_lines else "")
        return factory

    return deco


def agent_names() -> list[str]:
    """Names of every registered agent, sorted."""
    return sorted(_REGISTRY)


def agent_descriptions() -> dict[str, str]:
    """One line describing each registered agent."""
    return dict(sorted(_DESCRIPTIONS.items()))


def is_policy_file(name: str) -> bool:
    """True when ``name`` is the path of an existing policy zip (a training run's ``policy.zip``
    or a checkpoint exported the same way), which :func:`make_agent` accepts as an agent."""
    return name.endswith(".zip") and os.path.isfile(name)


def is_agent(name: str) -> bool:
    """True for a registered agent name or a policy file path."""
    return name in _REGISTRY or is_policy_file(name)


def make_agent(name: str, **kwargs: Any) -> Agent:
    """Build the agent registered as ``name``, or the PPO policy in the zip file ``name``; an
    unknown name lists the valid ones."""
    if name not in _REGISTRY and is_policy_file(name):
        return PolicyAgent.from_file(name, name=name)
    if name not in _REGISTRY:
        raise UnknownNameError(f"unknown agent {name!r}; valid agents: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name](**kwargs)
