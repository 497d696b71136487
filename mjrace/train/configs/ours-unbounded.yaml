# Ours with PPO's updates unbounded (target_kl 0, SB3's default): the configuration of every run
# before 2026-12-19, kept to reproduce the late-training decline (results/decline,
# docs/training.md). Unbounded, the updates' approx_kl grows from 0.015 (first 100k steps) to
# 0.09-0.25 after 1M as the policy's std shrinks from 0.47 to 0.16, while the episodes that end at
# a wall grow to 70 %; ours.yaml now stops an update's epochs at 1.5 x 0.02.
extends: ours
method: ours-unbounded
description: "ours with PPO's update epochs never stopped early (target_kl 0; runs before 2026-12-19)"
ppo:
  target_kl: 0.0
