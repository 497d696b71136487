# Ours with the Tanh on the sampled action instead of on the Gaussian's mean (a squashed
# Gaussian, network.squash: sample): an experiment on the gap between the
# policy PPO trains and the one that races (docs/training.md, "The behaviour and its mean").
# With the Tanh on the mean, the curriculum policies sit at its flat end (throttle mean
# 0.98-0.99 for half of the steps, where the gradient is 2-4 % of its value at zero), and the
# clipped noise makes the sampled behaviour slower than the mean the races use: alone on the
# real tire the final policy of results/decline/ours-gamma995-2M finishes 42 of 96 episodes
# sampled and 16 of 96 with its mean. Everything else as in ours.yaml (gamma 0.995). Result
# (seed 1, results/decline): the gap closes (23 against 27 of 96 finished) but both are below
# the Tanh-on-the-mean policy's of the same seed (71 against 87), so ours keeps the paper's layer.
extends: ours
method: ours-squashed
description: "ours with a squashed Gaussian (the Tanh on the sampled action)"
network: {squash: sample}
