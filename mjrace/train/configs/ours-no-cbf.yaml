# Ours without the CBF: the tire curriculum only (no shield). Everything else as in ours.yaml.
extends: ours
method: ours-no-cbf
description: "PPO tracking the raceline-objective MCTS plan, racing line in the observation, tire curriculum only"
env:
  cbf: {enabled: false, shield: {lambda1_0: 0.25, lambda2_0: 0.25}}
  # No shield: a wall hit ends the episode, so no stall rule (as trained and shipped).
  race: {stall_time_s: 0.0}
curriculum:
  cbf: false
