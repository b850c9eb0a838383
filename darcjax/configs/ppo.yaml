# Ablation arm: PPO from Brax (brax.training.agents.ppo.train) through darcjax.env.adapters.brax, on the
# corridor_3m setting of corridor_3m.yaml (same env, reward, networks' sizes, evaluation protocol). Needs the
# brax extra. A GPU run: python -m darcjax.train --config configs/ppo.yaml --seeds 1 --out runs/ppo_c3
base: corridor_3m.yaml
env:
  num_envs: 2048
agent:
  algo: ppo
ppo:
  learning_rate: 3.0e-4
  entropy_cost: 1.0e-2
  unroll_length: 20
  batch_size: 256
  num_minibatches: 8
  num_updates_per_batch: 4
  reward_scaling: 0.01
  clipping_epsilon: 0.2
  gae_lambda: 0.95
  max_grad_norm: 1.0
train:
  total_env_steps: 20000000
  eval_every: 1000000
pools:  # unused by PPO; kept small so the memory checks have nothing to refuse
  ordinary_capacity: 1000
  excellent_capacity: 1000
