# Ablation arm PEEMEF-DARC, the full method: DARC, the excellent pool seeded with 2000 pinned planner
# demonstrations (demos/corridor_3m.npz, from python -m darcjax.collect), and the M = 0.7 batch mix.
base: corridor_3m.yaml
pools:
  demonstrations: demos/corridor_3m.npz
  demonstrations_into: excellent
  pin_demonstrations: true
