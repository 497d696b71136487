# Ours with a bound on each PPO update: the epochs over a rollout stop once the approximate KL
# between the old and the new policy passes 1.5 x 0.02; everything else as in ours.yaml. An
# experiment on the late-training decline (docs/training.md): in `ours` the updates' approx_kl
# grows from 0.015 (first 100k steps) to 0.09-0.12 after 1M as the policy's std shrinks from
# 0.47 to 0.19, with a clip fraction of 0.27, while the episodes that end at a wall grow to 70 %.
extends: ours
method: ours-target-kl
description: "ours with PPO's update epochs stopped early at an approx_kl of 1.5 x 0.02"
ppo:
  target_kl: 0.02
