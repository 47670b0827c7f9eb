# Kinematic fitting (poses only); everything else as fit/default.
defaults:
  - default
  - _self_
method: kinematic
