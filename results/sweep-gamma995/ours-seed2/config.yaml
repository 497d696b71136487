method: ours
description: PPO tracking the raceline-objective MCTS plan, racing line in the observation,
  tire and CBF curriculum
env:
  observation:
    reference: raceline
  target:
    source: planner
    objective: raceline
    planner_iterations: 50
    obey_lane_rule: true
  cbf:
    enabled: true
    shield:
      lambda1_0: 0.12
      lambda2_0: 0.12
  race:
    laps: 2
    max_time_s: 40.0
    end_on_wall_collision: true
    stall_time_s: 4.0
  reward:
    k_progress: 0.5
    k_lane_rule: 1.0
curriculum:
  enabled: true
  tire: true
  cbf: true
  t_start_frac: 0.25
  t_end_frac: 0.75
ppo:
  learning_rate: 0.0003
  n_steps: 256
  batch_size: 1024
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  log_std_init: -0.7
  learning_rate_final_frac: 1.0
  target_kl: 0.02
network:
  layers: 8
  units: 128
  activation: tanh
training:
  total_steps: 2000000
  n_envs: 16
  tracks: paper16
  vec_env: batched
  seed: 2
  checkpoint_every: 50000
  snapshot_every: 100000
  normalize_obs: true
  normalize_reward: true
  clip_obs: 10.0
  device: cpu
  workers: 0
  update_threads: 1
evaluation:
  every: 250000
  tracks: test
  opponent: mcts-lqr
  races_per_track: 2
  laps: 3
opponents:
  agents:
  - pure-pursuit
  - lqr
  follower_weight: 2.0
  agent_weight: 1.0
  snapshot_weight: 1.0
  speed_min: 0.5
  speed_max: 0.95
  max_snapshots: 3
  solo_fraction: 0.0
