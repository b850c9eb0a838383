# The recommended config for a policy to deploy: DARC with the excellent-experience mix (as
# corridor_3m.yaml) trained on a mix of layout families, 4,096 environments, each starting on its own layout
# from a bank of 4,096 (procedural corridors and rooms, and the paper's two corridors with their obstacles
# jittered), evaluated during training on the procedural held-out set (1,000 layouts from seeds reserved
# for evaluation, one episode each). After training:
#   python -m darcjax.evaluate --run RUN --suite heldout --json heldout.json
# Sized for one GPU (pools ~3.4 GB). The batch size, updates per iteration and learning rates below are a
# starting point chosen by the replay ratio (8 sampled rows per stored transition; corridor_3m.yaml has 16),
# not tuned. The action penalty is measured (docs/results.md, "general.yaml with the action penalty"), at
# the one run length tried with it, 12M steps: 3 seeds took 101 s of training on one H100, and seed 2 is the
# shipped `general` policy (darcjax/policies/general/README.md; that run's ordinary pool held 12.1M rows).
base: corridor_3m.yaml
env:
  arena: mix
  num_envs: 4096
  mix:
    corridor: 0.4
    rooms: 0.3
    corridor_3m: 0.15
    corridor_2m: 0.15
  mix_layouts: 4096
  mix_jitter: 0.3
  lidar_backend: planar  # the beams solved in the lidar plane: mjx.ray's ranges to float32 rounding, 3.5-4.6x the mix's env steps/s on a CPU
agent:
  batch_size: 1024  # to be tuned on a GPU
  actor_lr: 1.0e-4  # to be tuned on a GPU
  critic_lr: 1.0e-3  # to be tuned on a GPU
  # Not the paper's loss: + 1.0 * mean |pi(s)|^2 (as corridor_3m_fast.yaml). One H100, 3 seeds: held-out
  # procedural success 0.872 against 0.845 without it (20M steps then), corridor_2m 0.943 against 0.867.
  action_penalty: 1.0
pools:
  ordinary_capacity: 12200000  # holds the whole run (12.12M transitions with the warm-up), as corridor_3m.yaml does
  excellent_capacity: 2000000
train:
  total_env_steps: 12000000  # without the penalty the held-out success levelled from about 7M of 20M steps
  warmup_transitions: 40960
  updates_per_iteration: 16  # to be tuned on a GPU
  chunk_iterations: 25
  eval_every: 1024000
  eval_arena: heldout
  eval_envs: 1000
  eval_episodes: 1000
  checkpoint_every: 2048000
