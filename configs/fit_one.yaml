# Fit one model to one demonstration:  python experiments/fit_one.py model.name=planar fit=kinematic
defaults:
  - fit_one_schema
  - model: default
  - fit: wrench
  - data: synthetic
  - hydra: default
  - _self_
