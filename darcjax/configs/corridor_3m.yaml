# DARC with the excellent-experience mix (M = 0.7, P = 0.1) on the 3 m corridor (the paper's Env-1), sized
# for one GPU. peemef_darc.yaml adds the planner's demonstrations (the full method).
# Departures from the paper's literal constants, each recorded in docs/results.md:
#   env.max_angular_velocity 0.6 rad/s (the -100 turn-rate cliff starts at 0.6; a saturated actor
#   otherwise pays it every step), agent.tau 0.005, and pools.ordinary_capacity 2.1M instead of 1M (the pool
#   holds the whole run; overwriting its first million transitions was measured to undo what the policy had
#   learned). The literal setting is paper_literal.yaml.
env:
  arena: corridor_3m
  robot: waffle
  num_envs: 256
  max_angular_velocity: 0.6
  lidar_noise: 0.01
agent:
  algo: darc
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  tau: 0.005
  critic_regularization: 0.01
  q_weight: 0.1
  batch_size: 256
pools:
  ordinary_capacity: 2100000  # more than the run's 2.03M transitions (warm-up included) + 2,000 demonstrations
  excellent_capacity: 1000000
  excellent_quantile: 0.1
  mix_ratio: 0.7
  repartition_every: 100
train:
  seed: 0
  total_env_steps: 2000000
  warmup_transitions: 10000
  updates_per_iteration: 8
  chunk_iterations: 100
  eval_every: 102400
  eval_arena: corridor_3m
  eval_envs: 1000
  eval_episodes: 1000
  checkpoint_every: 204800
  keep_checkpoints: 3
