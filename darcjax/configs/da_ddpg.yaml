# Ablation arm: DA-DDPG (double actors, one critic) with one uniform replay buffer.
base: corridor_3m.yaml
agent:
  algo: da_ddpg
pools:
  mix_ratio: 0.0
  excellent_quantile: 0.0
  excellent_capacity: 1
