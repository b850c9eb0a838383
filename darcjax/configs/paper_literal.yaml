# The paper's constants taken literally: the robot's full angular range (+-1.82 rad/s on the Waffle),
# tau 0.001 and a 1e6-row ordinary pool. Kept for comparison; see docs/results.md for why the shipped
# configs depart from it.
base: corridor_3m.yaml
env:
  max_angular_velocity: null
agent:
  tau: 0.001
pools:
  ordinary_capacity: 1000000
