# Ablation arm "DARC + PEE": DARC whose replay is seeded with 2000 expert demonstrations (priority excellent
# experience, recorded by `python -m darcjax.collect --config configs/corridor_3m.yaml --transitions 2000
# --out darcjax/configs/demos/corridor_3m.npz`), without the excellent/ordinary batch mixing: the
# demonstrations go into the ordinary (uniform) pool, pinned, and mix_ratio 0 never reads the excellent pool.
base: corridor_3m.yaml
agent:
  algo: darc
pools:
  mix_ratio: 0.0
  excellent_quantile: 0.0
  excellent_capacity: 1
  demonstrations: demos/corridor_3m.npz
  demonstrations_into: ordinary
  pin_demonstrations: true
