# fit_vs_samples only: fit every window by both methods (kinematic, and kinematic + wrench).
defaults:
  - wrench
  - _self_
method: both
