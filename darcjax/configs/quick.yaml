# A few minutes on a laptop CPU: the open room, 64 environments. The default of `python -m darcjax.train`.
base: corridor_3m.yaml
env:
  arena: open
  num_envs: 64
train:
  total_env_steps: 300000
  updates_per_iteration: 2
  eval_every: 25600
  eval_arena: open
  eval_envs: 256
  eval_episodes: 256
  checkpoint_every: 51200
pools:
  ordinary_capacity: 320000  # holds the whole run (310,848 transitions with the warm-up): nothing is overwritten
  excellent_capacity: 100000
