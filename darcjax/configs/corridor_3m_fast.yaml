# corridor_3m.yaml sized for wall-clock speed on one GPU: DARC and the excellent-experience mix as in the
# faithful config, with 4x the environments, 4x the batch and 2 instead of 8 updates per step.
# NOT YET MEASURED: a starting point for the GPU sweep of docs/benchmarks.md, not a tuned config; whether
# it learns corridor_3m, and how fast, is unknown. Use corridor_3m.yaml for results.
env:
  arena: corridor_3m
  robot: waffle
  num_envs: 1024
  max_angular_velocity: 0.6
  lidar_noise: 0.01
agent:
  algo: darc
  actor_lr: 3.0e-4
  critic_lr: 1.0e-3
  tau: 0.005
  critic_regularization: 0.01
  q_weight: 0.1
  batch_size: 1024
pools:
  ordinary_capacity: 6200000  # holds the whole run (6M steps, warm-up included)
  excellent_capacity: 1000000
  excellent_quantile: 0.1
  mix_ratio: 0.7
  repartition_every: 100
train:
  seed: 0
  total_env_steps: 6000000
  warmup_transitions: 10240
  updates_per_iteration: 2
  chunk_iterations: 50
  eval_every: 204800
  eval_arena: corridor_3m
  eval_envs: 1000
  eval_episodes: 1000
  checkpoint_every: 0
  keep_checkpoints: 1
  checkpoint_pools_max_mb: 0
