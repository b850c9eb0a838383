# DARC with the excellent-experience mix in the maze (goals near the corners).
base: corridor_3m.yaml
env:
  arena: maze
  # Grid paths reach 40 m; 1000 steps at 0.26 m/s cover 26 m, so a quarter of the tasks would be impossible.
  max_steps: 2500
pools:
  ordinary_capacity: 6100000  # holds the whole run, as in corridor_3m.yaml
train:
  total_env_steps: 6000000
  eval_arena: maze
