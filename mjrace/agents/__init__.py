"""Every agent by name: the registry above the classical controllers and the learned policies.

``make_agent("mcts-lqr")``, ``make_agent("ours")`` or ``make_agent("runs/ours/policy.zip")``;
:func:`agent_names` lists the registered names. Importing this package registers the built-in
agents (:mod:`mjrace.agents.classical`). The layer sits above :mod:`mjrace.task` (a learned
agent observes the race through the task's observer) and below the environments, which make
their opponents by name.
"""

from mjrace.agents import classical  # noqa: F401  (registers the built-in agents)
from mjrace.agents.registry import (
    agent_descriptions,
    agent_names,
    is_agent,
    is_policy_file,
    make_agent,
    register_agent,
)

__all__ = ["agent_descriptions", "agent_names", "is_agent", "is_policy_file", "make_agent", "register_agent"]
