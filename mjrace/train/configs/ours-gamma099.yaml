# Ours with the discount of every run before 2026-12-20 (fourth session), gamma 0.99: kept to
# reproduce what is left of the late-training decline (results/decline, "Third factor";
# docs/training.md). At 0.99 and 20 ms steps the policy sees about 2 s ahead; the curriculum runs,
# taught fast on the grippy t_s = 0 tire, then keep crashing on the real one (68-73 % of episodes
# at a wall after t_end, seed 0); ours.yaml now uses 0.995 (about 4 s), under which three runs of
# two seeds re-learned the real tire (25-40 % in their last window).
extends: ours
method: ours-gamma099
description: "ours with gamma 0.99 (a ~2 s horizon; every run before 2026-12-20)"
ppo:
  gamma: 0.99
