"""The actor-critic of the paper: MLPs (8 x 128 Tanh by default) with a Tanh at the action end.

The paper puts "a Tanh layer at the end to restrict the output steering and throttle to their
ranges". :class:`TanhMeanPolicy` is SB3's ``ActorCriticPolicy`` with exactly that: the Gaussian
mean is ``tanh(W h + b)`` in ``[-1, 1]``. Sampled actions (mean plus Gaussian noise, used only
for exploration during training) are clipped to the action box by SB3; the deterministic action
used at race time is the Tanh output itself. Compared with squashing the sample (gSDE's
``squash_output``) this keeps PPO's exact Gaussian log-likelihood and the paper's bounded
deterministic output; compared with a plain clipped Gaussian it keeps the mean itself inside the
box, so the policy cannot drift its mean far outside ``[-1, 1]`` where the gradient vanishes.

That Tanh has a cost of its own, measured in docs/training.md ("The behaviour and its mean"):
a policy that wants full throttle on the straights drives its mean to the Tanh's flat end
(``tanh`` 0.98-0.99 for half of the steps of the curriculum runs), where the gradient of the
mean is 2-4 % of its value at zero, and the clipped noise of constant size around it makes the
sampled behaviour slower than its mean (a throttle of 0.87 on average for a mean of 0.98 and a
standard deviation of 0.3): the policy PPO trained is not the one that races.
:class:`SquashedGaussianPolicy` (``network.squash: sample``) puts the Tanh on the sample
instead, SAC's squashed Gaussian: the Gaussian lives before the Tanh, so its mean keeps its full
gradient at any size, the noise in action space shrinks towards the bounds, and the race-time
action ``tanh(mean)`` is the median of the sampled behaviour. PPO's ratio is unchanged by the
squashing (the Tanh's Jacobian is the same in the old and the new log-likelihood of an action).
Tried on ``ours`` (seed 1, 2M steps): it closes the gap between the mean and the sampled policy,
but both drive worse than the Tanh-on-the-mean policy of the same seed, so the methods keep the
paper's layer (``squash: mean``) and ``ours-squashed`` keeps the experiment.
"""

from __future__ import annotations

import torch
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.preprocessing import get_action_dim
from torch import nn


class BoundedPolicy(ActorCriticPolicy):
    """An ``ActorCriticPolicy`` with a Tanh somewhere that bounds its actions; each subclass says
    where, and so what its deterministic (race-time) action is."""

    def race_action(self, latent_pi: torch.Tensor) -> torch.Tensor:
        """The deterministic action from the actor's latent: SB3's ``mode()`` of the action
        distribution, without building the distribution (a policy file's actor calls it every
        control step)."""
        raise NotImplementedError


class TanhMeanPolicy(BoundedPolicy):
    """``ActorCriticPolicy`` whose action mean passes through a final ``Tanh``."""

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        # The Linear keeps its parameters (already in the optimiser); Tanh has none.
        self.action_net = nn.Sequential(self.action_net, nn.Tanh())

    def race_action(self, latent_pi: torch.Tensor) -> torch.Tensor:
        return self.action_net(latent_pi)


class SquashedGaussianPolicy(BoundedPolicy):
    """``ActorCriticPolicy`` whose sampled action (mean plus noise) passes through a ``Tanh``.

    The deterministic action is ``tanh(mean)``; the entropy has no closed form, and PPO then
    estimates it from the log-likelihood (the methods train with ``ent_coef`` 0).
    """

    def _build(self, lr_schedule) -> None:
        # Same parameters as the plain Gaussian (a Linear for the mean, a state-free log-std).
        self.action_dist = SquashedDiagGaussianDistribution(get_action_dim(self.action_space))
        super()._build(lr_schedule)

    def race_action(self, latent_pi: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.action_net(latent_pi))


SQUASHES = {"mean": TanhMeanPolicy, "sample": SquashedGaussianPolicy}
"""Policy class for each ``network.squash``: where the Tanh that bounds the action sits."""


def policy_class(network) -> type[BoundedPolicy]:
    """The policy class of a :class:`~mjrace.train.config.NetworkConfig` (``squash``)."""
    return SQUASHES[network.squash]


ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


def policy_kwargs(network, log_std_init: float) -> dict:
    """SB3 ``policy_kwargs`` for a :class:`~mjrace.train.config.NetworkConfig`."""
    arch = [network.units] * network.layers
    return dict(
        net_arch=dict(pi=list(arch), vf=list(arch)),
        activation_fn=ACTIVATIONS[network.activation],
        log_std_init=log_std_init,
    )
