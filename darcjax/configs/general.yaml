# The recommended config for a policy to deploy: DARC with the excellent-experience mix (as
# corridor_3m.yaml) trained on a mix of layout families, 4,096 environments, each starting on its own layout
# from a bank of 4,096 (procedural corridors and rooms, and the paper's two corridors with their obstacles
# jittered), evaluated during training on the validation set (1,000 procedural layouts from seeds reserved
# for choosing checkpoints, one episode each; the held-out benchmark's families and shares, not its
# layouts), so the benchmark plays no part in choosing the best checkpoint. After training, choose the seed
# to export on the validation set too, then report the benchmark:
#   python -m darcjax.evaluate --run RUN --arena validation --episodes 1000 --json validation.json
#   python -m darcjax.evaluate --run RUN --suite heldout --json heldout.json
# Sized for one GPU (pools ~7.6 GB a seed). The batch size, updates per iteration and learning rates
# below are a starting point chosen by the replay ratio (8 sampled rows per stored transition;
# corridor_3m.yaml has 16), not tuned. The action penalty is measured (docs/results.md, "general.yaml with
# the action penalty"), and so are the 30M steps with both learning rates decaying to zero ("general.yaml
# for 30M steps, learning rates decaying to zero"): 3 seeds took 256 s of training on one H100, and seed 2
# is the shipped `general` policy (darcjax/policies/general/README.md).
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
  # Not the paper's constant rates: both fall linearly to 0 over the run's cross updates (117,200 at its
  # 30M steps: 293 chunks of 25 iterations of 16), as corridor_3m_fast.yaml's do. One H100, 3 seeds, 30M
  # steps with it: corridor_2m_test 0.898 and corridor_2m 0.967, against 0.769 and 0.943 for 12M steps at
  # constant rates; the procedural held-out set 0.879 against 0.872.
  lr_decay_updates: run
  lr_final_fraction: 0.0
pools:
  ordinary_capacity: 30100000  # holds the whole run (30.04M transitions with the warm-up), as corridor_3m.yaml does
  excellent_capacity: 2000000
train:
  total_env_steps: 30000000  # the procedural held-out success levelled near 0.88 from about 14M steps
  warmup_transitions: 40960
  updates_per_iteration: 16  # to be tuned on a GPU
  chunk_iterations: 25
  eval_every: 1024000
  eval_arena: validation  # the run of docs/results.md ran on heldout (then the only procedural evaluation set)
  eval_envs: 1000
  eval_episodes: 1000
  checkpoint_every: 2048000
