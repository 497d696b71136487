# Ablation of ours without any curriculum: the real tire and no shield from the first step (the
# paper's "training rewards" comparison). Everything else as in ours.yaml.
extends: ours
method: ours-no-curriculum
description: "Ablation: ours with no curriculum (real tire from the start, no CBF shield)"
env:
  cbf: {enabled: false, shield: {lambda1_0: 0.25, lambda2_0: 0.25}}
  race: {stall_time_s: 0.0}
curriculum:
  enabled: false
  tire: false
  cbf: false
