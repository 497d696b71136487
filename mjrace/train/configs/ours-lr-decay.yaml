# Ours with a step size that decays linearly to a tenth over the run; everything else as in
# ours.yaml. An experiment on the late-training decline of the 2M runs (docs/training.md): with
# the constant 3e-4, laps per episode and validation wins fall from about 1M steps on.
extends: ours
method: ours-lr-decay
description: "ours with the PPO step size decaying linearly from 3e-4 to 3e-5 over the run"
ppo:
  learning_rate_final_frac: 0.1
