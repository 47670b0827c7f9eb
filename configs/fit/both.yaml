# fit_vs_samples only: fit every window by both methods (kinematic, and kinematic + wrench).
defaults:
  - default
  - _self_
method: both
