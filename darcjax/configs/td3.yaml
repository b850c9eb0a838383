# Ablation arm: TD3 with one uniform replay buffer.
base: corridor_3m.yaml
agent:
  algo: td3
pools:
  mix_ratio: 0.0
  excellent_quantile: 0.0
  excellent_capacity: 1
