# The paper's constants taken literally: the robot's full angular range (+-1.82 rad/s on the Waffle) and
# tau 0.001. Kept for comparison; see docs/results.md for why the shipped configs depart from it.
base: corridor_3m.yaml
env:
  max_angular_velocity: null
agent:
  tau: 0.001
