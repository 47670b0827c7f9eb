# Kinematic + wrench fitting (the paper's method); everything else as fit/default.
defaults:
  - default
  - _self_
method: wrench
