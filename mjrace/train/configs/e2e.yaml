# End-to-end PPO: no hierarchical controller (no target), no racing line, no curriculum.
# Everything else as in ours.yaml.
extends: ours
method: e2e
description: "End-to-end PPO: no planner target, no racing line, no curriculum"
env:
  observation: {reference: centerline}
  target: {source: none}
  cbf: {enabled: false, shield: {lambda1_0: 0.25, lambda2_0: 0.25}}
  race: {stall_time_s: 0.0}
curriculum:
  enabled: false
  tire: false
  cbf: false
