# corridor_3m.yaml (DARC with the excellent-experience mix) set for wall-clock speed on one GPU: more
# environments, larger batches, fewer updates per environment step. Candidate settings; see docs/results.md.
base: corridor_3m.yaml
env:
  num_envs: 1024
agent:
  batch_size: 1024
  actor_lr: 3.0e-4
  critic_lr: 1.0e-3
pools:
  ordinary_capacity: 2100000
train:
  total_env_steps: 2000000
  updates_per_iteration: 4
  chunk_iterations: 50
  eval_every: 102400
  checkpoint_every: 512000
  checkpoint_pools_max_mb: 0  # checkpoints without the pools: a resume refills them (seconds saved per save)
