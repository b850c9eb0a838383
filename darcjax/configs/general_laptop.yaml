# general.yaml at the scale of one CPU: the same layout mix, bank and held-out evaluation, with 64
# environments and 2 cross updates of batch 256 per iteration (16 sampled rows per stored transition, as
# corridor_3m.yaml), 1M env steps. It trained the shipped `general` policy (darcjax/policies/general) in
# 61 minutes on a 2-core CPU; its held-out table is in docs/results.md. Below general.yaml's targets: the
# narrow held-out corridor (corridor_2m_test) mostly ends in collisions.
base: general.yaml
env:
  num_envs: 64
agent:
  batch_size: 256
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
