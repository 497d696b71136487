# Thakkar et al. 2022: centerline errors only, min-time MCTS objective, the real tire from the
# start. Everything else as in ours.yaml.
extends: ours
method: thakkar
description: "Thakkar et al.: PPO tracking the min-time MCTS plan, no racing line in the observation, no curriculum"
env:
  observation: {reference: centerline}
  target: {objective: min_time}
  cbf: {enabled: false, shield: {lambda1_0: 0.25, lambda2_0: 0.25}}
  race: {stall_time_s: 0.0}
curriculum:
  enabled: false
  tire: false
  cbf: false
