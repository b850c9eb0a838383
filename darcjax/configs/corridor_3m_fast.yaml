# corridor_3m.yaml sized for wall-clock speed on one GPU: DARC and the excellent-experience mix as in the
# faithful config, with 2x the environments, 2x the batch, 4 instead of 8 cross updates per iteration (8
# sampled rows per stored transition instead of 16) and a 3x higher actor learning rate. Chosen by a
# one-seed sweep of six settings (docs/results.md, "A config for wall-clock speed on corridor_3m"): every
# setting with 1,024 or more environments failed within 4-10M steps (stood still, or collided). On one H200
# (3 seeds): 3.5x the faithful config's env steps/s, seed mean at 0.9 after 22.7 s against its 27.1 s,
# each seed at 0.95 after 16-23 s; the seeds' last evaluations still swing by up to 18 points.
# The action penalty below came after that sweep (docs/results.md, "The stand-still of the large arms"), and
# the learning-rate decay after that ("Learning rates that decay to zero", one H100, 3 seeds: every seed's
# last five evaluations within 3.7 points, seed mean 0.955 at the end, against 22-28 points and 0.880 without).
base: corridor_3m.yaml
env:
  num_envs: 512
agent:
  actor_lr: 3.0e-4
  batch_size: 512
  # Not the paper's loss: + 1.0 * mean |pi(s)|^2 keeps the actors' tanh off the corner of the action square
  # they otherwise run into with more environments (the robot drives in small circles). One H100, 3 seeds each:
  # seed mean first at 0.95 after 1.85M steps (best 0.981) with it; best 0.920 in 3M steps without.
  action_penalty: 1.0
  # Not the paper's constant rates: both fall linearly to 0 over the run's cross updates (23,600 at its 3M
  # steps: 5,900 iterations of 4), so the policy handed over at the end has stopped moving; `run` follows
  # train.total_env_steps when that changes.
  lr_decay_updates: run
  lr_final_fraction: 0.0
pools:
  ordinary_capacity: 3100000  # holds the whole run (3.0M steps, warm-up included)
train:
  total_env_steps: 3000000
  warmup_transitions: 10240
  updates_per_iteration: 4
  chunk_iterations: 100
  eval_every: 102400
  checkpoint_every: 0
  keep_checkpoints: 1
  checkpoint_pools_max_mb: 0
