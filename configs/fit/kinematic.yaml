defaults:
  - wrench
  - _self_
method: kinematic
