"""The actor-critic of the paper: MLPs (8 x 128 Tanh by default) with a Tanh on the action mean.

The paper puts "a Tanh layer at the end to restrict the output steering and throttle to their
ranges". :class:`TanhMeanPolicy` is SB3's ``ActorCriticPolicy`` with exactly that: the Gaussian
mean is ``tanh(W h + b)`` in ``[-1, 1]``. Sampled actions (mean plus Gaussian noise, used only
for exploration during training) are clipped to the action box by SB3; the deterministic action
used at race time is the Tanh output itself. Compared with squashing the sample (gSDE's
``squash_output``) this keeps PPO's exact Gaussian log-likelihood and the paper's bounded
deterministic output; compared with a plain clipped Gaussian it keeps the mean itself inside the
box, so the policy cannot drift its mean far outside ``[-1, 1]`` where the gradient vanishes.
"""

from __future__ import annotations

from stable_baselines3.common.policies import ActorCriticPolicy
from torch import nn


class TanhMeanPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` whose action mean passes through a final ``Tanh``."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        # The Linear keeps its parameters (already in the optimiser); Tanh has none.
        self.action_net = nn.Sequential(self.action_net, nn.Tanh())


ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


def policy_kwargs(network, log_std_init: float) -> dict:
    """SB3 ``policy_kwargs`` for a :class:`~mjrace.train.config.NetworkConfig`."""
    arch = [network.units] * network.layers
    return dict(
        net_arch=dict(pi=list(arch), vf=list(arch)),
        activation_fn=ACTIVATIONS[network.activation],
        log_std_init=log_std_init,
    )
