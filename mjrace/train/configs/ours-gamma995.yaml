# Ours with a longer discount horizon, gamma 0.995 (0.99 in ours.yaml): an experiment on what is
# left of the late-training decline (docs/training.md, "The sweep's seed 0"). At 0.99 and 20 ms
# steps the policy sees about 2 s ahead, so a speed that crashes costs it little of what the lap
# would still pay; the curriculum runs, taught fast on the grippy t_s = 0 tire, keep crashing on
# the real one (68-73 % of episodes at a wall after t_end, against 15-18 % without the
# curriculum). At 0.995 the horizon is about 4 s; everything else as in ours.yaml.
extends: ours
method: ours-gamma995
description: "ours with gamma 0.995 (a ~4 s horizon instead of ~2 s)"
ppo:
  gamma: 0.995
