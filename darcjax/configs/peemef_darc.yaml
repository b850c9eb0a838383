# Ablation arm: DARC with the excellent pool and the M = 0.7 mix (multi-source experience fusion).
base: corridor_3m.yaml
