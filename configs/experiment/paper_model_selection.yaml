# @package _global_
# Experiment 2 at the paper's size: 9 demonstrators x 2 trials x 3 segments per model.
#   python experiments/model_selection.py experiment=paper_model_selection
defaults:
  - override /fit: kinematic
  - override /population: paper
segment_seconds: 3.33
training_per_model: 10
