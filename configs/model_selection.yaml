# Experiment 2 (paper Fig. 9): model selection on 3.33 s segments.
#   python experiments/model_selection.py [population=small]
defaults:
  - model_selection_schema
  - fit: kinematic      # the paper fits every candidate kinematically here
  - data: synthetic
  - population: paper
  - hydra: default
  - _self_
  - optional experiment: null   # experiment/*.yaml override everything above
models: [point_on_plane, point_on_line, planar, planar_relaxed, prismatic, prismatic_relaxed, axial, axial_relaxed]
segment_seconds: 3.33
training_per_model: 10
fit:
  restarts: 4
  irls_iterations: 5
figures: true
