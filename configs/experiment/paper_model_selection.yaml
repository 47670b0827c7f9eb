# @package _global_
# Experiment 2 at the paper's size: 9 demonstrators x 2 trials x 3 segments per model.
#   python experiments/model_selection.py experiment=paper_model_selection
# Segments, training split and kinematic fitting: the library's defaults, the paper's.
defaults:
  - override /population: paper
