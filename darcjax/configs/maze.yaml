# PEEMEF-DARC in the maze (goals near the corners).
base: corridor_3m.yaml
env:
  arena: maze
train:
  total_env_steps: 6000000
  eval_arena: maze
