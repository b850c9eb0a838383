# general.yaml at the scale of one CPU: the same layout mix, bank and validation evaluation, with 64
# environments and 2 cross updates of batch 256 per iteration (16 sampled rows per stored transition, as
# corridor_3m.yaml), 1M env steps. One seed trained in 61 minutes on a 2-core CPU (the first policy shipped
# as `general`, since replaced by one trained with general.yaml on a GPU; it chose its checkpoint on the
# held-out set, train.eval_arena=heldout); its held-out table is in docs/results.md. Below general.yaml's
# targets: the narrow held-out corridor (corridor_2m_test) mostly ends in collisions.
base: general.yaml
env:
  num_envs: 64
agent:
  batch_size: 256
  # Not general.yaml's 1.0: the runs of docs/results.md at this scale were without the penalty. One seed with
  # it ("A larger collision penalty, or the action penalty") gained on the procedural set (0.801 / 0.826 at
  # its best / last checkpoint, against 0.772) and on corridor_2m_test, and collided more on the 3 m corridors.
  action_penalty: 0.0
  # constant rates, as this config's recorded runs; general.yaml's `run` would decay over this run
  lr_decay_updates: 0
pools:
  ordinary_capacity: 1020000  # holds the whole run (1,010,240 transitions with the warm-up)
  excellent_capacity: 200000
train:
  total_env_steps: 1000000
  warmup_transitions: 10240
  updates_per_iteration: 2
  eval_every: 51200
  eval_envs: 256
  eval_episodes: 256
  checkpoint_every: 204800
