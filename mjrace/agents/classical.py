"""The built-in agents under their names: the classical stack and the shipped policies."""

from __future__ import annotations

from typing import Any

from mjrace.agents.policy import POLICY_DIR, PolicyAgent
from mjrace.agents.registry import register_agent
from mjrace.control.hierarchical import HierarchicalAgent
from mjrace.control.lqr import LQRAgent
from mjrace.control.pure_pursuit import PurePursuitAgent
from mjrace.control.recovery import RecoveryConfig

register_agent("pure-pursuit", "pure-pursuit follower of the racing line with its speed profile")(PurePursuitAgent)
register_agent("lqr", "discrete LQR tracker of the racing line or a planner lane (eq. 2)")(LQRAgent)
register_agent(
    "mcts-lqr", "the paper's classical baseline: MCTS plan (raceline objective) tracked by LQR"
)(HierarchicalAgent)


def _shipped_policy(method: str):
    def make(path: str | None = None, recovery: bool = True, **_: Any) -> PolicyAgent:
        rc = RecoveryConfig(enabled=bool(recovery))
        return PolicyAgent.from_file(path or POLICY_DIR / f"{method}.zip", name=method, recovery=rc)

    make.__doc__ = f"Trained PPO policy of the '{method}' method (mjrace/assets/policies/{method}.zip)."
    return make


#: The shipped policies: 2M steps (the paper's budget) on the car with its speed limiter, each the
#: checkpoint its run did best with on the validation tracks (``mjrace select-checkpoint``;
#: ``mjrace/assets/policies/<name>.selection.json``).
_DESCRIPTIONS = {
    "ours": "PPO + raceline MCTS, racing line in the observation, tire + CBF curriculum (mjrace/assets/policies/ours.zip)",
    "ours-no-cbf": "PPO + raceline MCTS, racing line in the observation, tire curriculum only",
    "thakkar": "Thakkar et al.: PPO + min-time MCTS, no racing line, no curriculum",
    "e2e": "end-to-end PPO: no planner, no racing line, no curriculum",
    "ours-no-curriculum": "ablation: ours trained with no curriculum (the real tire from the start, no shield)",
}
for _name, _desc in _DESCRIPTIONS.items():
    register_agent(_name, _desc)(_shipped_policy(_name))
