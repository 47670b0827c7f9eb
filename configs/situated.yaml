# Experiment 3 (paper Fig. 10): espresso-like composite demonstrations, end to end.
#   python experiments/situated.py [lift_cup_probability=0.5]
defaults:
  - situated_schema
  - fit: wrench
  - data: synthetic
  - population: paper
  - hydra: default
  - _self_
  - optional experiment: null   # experiment/*.yaml override everything above
models: [planar_relaxed, prismatic_relaxed, axial_relaxed]
kinematic_models: [prismatic_relaxed, axial_relaxed]   # the paper: 1-DOF models kinematic
lift_cup_probability: 0.3333333333333333   # the paper: 6 of 18 cups lifted
piece_seconds: 3.0
min_iou: 0.5
fit:
  restarts: 4
  irls_iterations: 5
figures: true
