# Ours with a penalty when the car's own fault ends its race (wall, off track, wrong way, stuck);
# everything else as in ours.yaml. An experiment on the late-training decline (docs/training.md):
# the episodes that end at a wall grow from 4-8 % to 74 % after 1M steps, and without the
# penalty such an end costs only the ~2 s of reward that gamma 0.99 still sees.
extends: ours
method: ours-crash-penalty
description: "ours with a terminal penalty k_crash = 10 for a race ended by the car's own fault"
env:
  reward: {k_progress: 0.5, k_crash: 10.0}
