# Fit one model to one demonstration:  python experiments/fit_one.py model=planar fit=kinematic
defaults:
  - fit_one_schema
  - model: planar_relaxed
  - fit: wrench
  - data: synthetic
  - hydra: default
  - _self_
