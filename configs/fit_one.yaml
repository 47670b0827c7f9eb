# Fit one model to one demonstration:  python experiments/fit_one.py model.name=planar fit=kinematic
# Defaults: the library's (experiments/schema.py generates the schema from its dataclasses).
defaults:
  - fit_one_schema
  - model: default
  - fit: default
  - data: synthetic
  - hydra: default
  - _self_
