# Ours: racing line in the observation, MCTS with the racing-line objective, tire + CBF curriculum.
method: ours
description: "PPO tracking the raceline-objective MCTS plan, racing line in the observation, tire and CBF curriculum"
env:
  observation: {reference: raceline}
  # obey_lane_rule: the planner plans in the race's lane-change rule (no lane change over a
  # straight with the rival within 25 m), and reward.k_lane_rule charges the policy for each
  # illegal lane change the race counts (the shipped policies: 63 in 48 test-track races). Runs
  # before 2026-12-20 had neither (docs/training.md, "The lane-change rule").
  target: {source: planner, objective: raceline, planner_iterations: 50, obey_lane_rule: true}
  # Shield time constants of 0.12 s (the standalone shield's default is 0.25 s): measured in the
  # t_s = 0 world, 0.12 s keeps a full-throttle, full-lock car off the wall from all 36 test
  # starts (as 0.25 s does) while an LQR racer behind it laps test-1 in 14.5 s; at 0.25 s the
  # shield brakes and steers a good driver into spins (wrong way on test-0), and a PPO policy
  # behind it learned only to creep (docs/training.md).
  cbf: {enabled: true, shield: {lambda1_0: 0.12, lambda2_0: 0.12}}
  # The shield keeps the car off the walls, so wall hits rarely end an episode: a car that
  # stalls (less than 2 m of new progress in 4 s) ends it instead of creeping for 40 s.
  race: {laps: 2, max_time_s: 40.0, end_on_wall_collision: true, stall_time_s: 4.0}
  # k_progress: dense progress shaping (the paper: 0); see docs/training.md
  reward: {k_progress: 0.5, k_lane_rule: 1.0}
curriculum:
  enabled: true
  tire: true
  cbf: true
  t_start_frac: 0.25   # paper: 500k of 2M
  t_end_frac: 0.75     # paper: 1.5M of 2M
ppo: &ppo
  learning_rate: 3.0e-4
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  # 0.995: a horizon of about 4 s at 20 ms steps (since 2026-12-20; 0.99 before, ours-gamma099):
  # with 2 s the curriculum runs did not re-learn the real tire after t_end (70 % of episodes at
  # a wall in their last window); with 4 s three runs of two seeds did (25-40 %).
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  log_std_init: -0.7
  learning_rate_final_frac: 1.0   # the step size at the end over the start: 1 = constant; < 1 = linear decay
  # Stop an update's epochs once approx_kl > 1.5 x this (0 = never, SB3's default). Unbounded,
  # the updates' KL grew from 0.015 to 0.1-0.25 as the policy's std shrank and the runs declined
  # after 1M steps (71 % of episodes ending at a wall at 1.4-1.5M); bounded at 0.02: 36 %, twice
  # the laps per episode (results/decline, docs/training.md). Runs before 2026-12-19 used 0.
  target_kl: 0.02
network: {layers: 8, units: 128, activation: tanh, squash: mean}
training:
  total_steps: 2000000
  n_envs: 16
  tracks: paper16
  # batched: the 16 envs in one worker process per CPU core (mjrace/train/vec_env.py); same
  # episodes as subproc (one process per env) or dummy, less wall time on few cores
  vec_env: batched
  workers: 0          # 0: one per CPU core
  update_threads: 0   # torch threads of the PPO update (0: as many as the run's workers); collecting uses 1
  seed: 0
  checkpoint_every: 50000
  snapshot_every: 100000
  normalize_obs: true
  normalize_reward: true
  clip_obs: 10.0
  device: cpu
evaluation:
  every: 250000
  tracks: test
  opponent: mcts-lqr
  races_per_track: 2
  laps: 3
opponents:
  agents: [pure-pursuit, lqr]
  follower_weight: 2.0
  agent_weight: 1.0
  snapshot_weight: 1.0
  speed_min: 0.5
  speed_max: 0.95
  max_snapshots: 3
  # Share of the 16 envs in which the learner drives alone (TimeTrial). The shipped policies were
  # trained with 0; 0.125 (2 of 16) mixes in the lone-car case they are evaluated on.
  solo_fraction: 0.0
