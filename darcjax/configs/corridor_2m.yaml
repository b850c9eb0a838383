# DARC with the excellent-experience mix on the 2 m corridor (the paper's Env-2).
base: corridor_3m.yaml
env:
  arena: corridor_2m
pools:
  ordinary_capacity: 4100000  # holds the whole run, as in corridor_3m.yaml
train:
  total_env_steps: 4000000
  eval_arena: corridor_2m
