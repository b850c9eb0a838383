# general.yaml shrunk to a CPU: the layout mix (a bank of 32) with 8 environments, small networks, a few
# chunks, evaluated on the first 8 validation layouts. It shows the pipeline end to end in about a minute
# (the test suite runs it); it does not train a useful policy.
base: general.yaml
env:
  lidar_backend: planar  # as general.yaml (inherited; stated here too)
  num_envs: 8
  mix_layouts: 32
  heldout_layouts: 8
  validation_layouts: 8
  max_steps: 60
agent:
  actor_hidden: [32, 32]
  critic_hidden: [32, 32]
  batch_size: 32
  # constant rates, as this config's recorded runs; general.yaml's `run` would decay over this run
  lr_decay_updates: 0
pools:
  ordinary_capacity: 2000
  excellent_capacity: 500
  repartition_every: 4
train:
  total_env_steps: 160
  warmup_transitions: 64
  updates_per_iteration: 1
  chunk_iterations: 5
  eval_every: 80
  eval_envs: 8
  eval_episodes: 8
  checkpoint_every: 80
